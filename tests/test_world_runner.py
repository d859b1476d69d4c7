"""The mock world through bridge.WorldClient against a real server on loopback behaves as the
in-process loop: the same episodes give the same metrics."""

import pytest

from bcssn_sim.run.worlds import run_episodes
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings
from unity_protocol.messages import WorldHello
from world.loop import run_local_episode
from world.sim import MockWorld

SCHEDULE = [("lead_brake", 0), ("crossing", 1)]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("planner", ["expert", "constant-velocity"])
def test_episodes_over_zenoh_match_the_local_loop(planner):
    endpoint = free_endpoint()
    with Server(ServerSettings(listen=[endpoint], planner=planner), make_planner(planner)):
        hello = WorldHello(world_id="runner-test", world_name="mock-world")
        with WorldClient(hello, connect=[endpoint]) as client:
            assert client.server_info.planner == planner
            remote = run_episodes(client, MockWorld(), SCHEDULE, progress=False)
    local = [
        run_local_episode(MockWorld(), make_planner(planner), name, seed, i) for i, (name, seed) in enumerate(SCHEDULE)
    ]
    for over_zenoh, in_process in zip(remote, local, strict=True):
        assert over_zenoh.steps == in_process.steps == len(over_zenoh.step_latency_ms)
        assert over_zenoh.collisions == in_process.collisions
        assert over_zenoh.miles == pytest.approx(in_process.miles, rel=1e-9)
