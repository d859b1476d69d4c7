"""What a world leaves behind on the server once it is gone: nothing that grows with the number of worlds."""

import subprocess
import sys
import textwrap

import pytest

from bridge.endpoints import free_endpoint
from tests.test_world_faults import kill, serve

pytestmark = pytest.mark.slow  # starts and stops world processes until the server's memory settles

SENDER = textwrap.dedent("""
    import sys
    from bridge.client import WorldClient
    from unity_protocol.messages import WorldHello
    from world.sim import MockWorld

    world = MockWorld()
    with WorldClient(WorldHello(world_id=sys.argv[2]), connect=[sys.argv[1]]) as client:
        for episode in range(5):  # the town map is ~240 kB: large enough for Zenoh's shared-memory path
            world.reset("plain", episode, episode)
            client.send_map(world.map_message(client.world_id))
""")


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS")) / 1024


def test_world_processes_that_come_and_go_leave_no_memory_behind():
    endpoint = free_endpoint()
    server = serve(endpoint)
    try:

        def world_process(i: int) -> None:
            subprocess.run([sys.executable, "-c", SENDER, endpoint, f"visitor-{i}"], check=True, timeout=120)

        world_process(0)  # the first one warms up allocations that stay (the planner, the codec, Zenoh's tables)
        before = rss_mb(server.pid)
        for i in range(1, 5):
            world_process(i)
        growth = rss_mb(server.pid) - before
        # Zenoh's shared memory kept ~20 MB per world process for good (eclipse-zenoh/zenoh#2787): 80 MB here
        assert growth < 15.0, f"server RSS grew {growth:.1f} MB over 4 world processes"
    finally:
        kill(server)
