"""cProfile over a real closed-loop evaluation: the server (its planning loop thread and its outbox thread, which
sends the replies) and the mock worlds (one thread each, real WorldClients over Zenoh on loopback), in one process
so that one script holds every profile. Prints the top functions of each by own time and by cumulative time.

    python bench/profile_eval.py --planner bcssn --worlds 4 --episodes 8 --top 25

``--pool``: the worlds as one pool, as ``bcssn-sim world`` runs them (``serve_pool``: a WorldPool stepped by one
thread, one ObservationBatch per step), instead of a thread per world.
"""

import argparse
import cProfile
import io
import pstats
import sys
import threading
import time
from collections.abc import Callable

from bcssn_sim.run.worlds import (
    ClientOptions,
    collecting_report,
    range_source,
    serve_pool,
    serve_worlds,
    world_hellos,
)
from bridge.endpoints import free_endpoint
from model.planners.registry import make_planner
from model.planners.runtime import PlannerRuntime
from server.outbox import Outbox
from server.server import Server
from server.settings import ServerSettings
from unity_protocol.messages import WorldHello
from world.ego import DynamicEgo
from world.pool import WorldPool
from world.sim import MockWorld


def profiled(target: Callable[[], None], sink: list[cProfile.Profile]) -> Callable[[], None]:
    def run() -> None:
        profile = cProfile.Profile()
        sink.append(profile)
        profile.enable()
        try:
            target()
        finally:
            profile.disable()

    return run


def profiled_source(take: Callable[[], int | None], sink: list[cProfile.Profile]) -> Callable[[], int | None]:
    """Each world thread starts its own profiler the first time it asks for an episode."""
    local = threading.local()

    def wrapped() -> int | None:
        if not hasattr(local, "profile"):
            local.profile = cProfile.Profile()
            sink.append(local.profile)
            local.profile.enable()
        episode = take()
        if episode is None:
            local.profile.disable()
        return episode

    return wrapped


def top(profiles: list[cProfile.Profile], sort: str, count: int) -> str:
    out = io.StringIO()
    pstats.Stats(*profiles, stream=out).strip_dirs().sort_stats(sort).print_stats(count)
    return out.getvalue()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner", default="bcssn")
    parser.add_argument("--worlds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--planner-threads", type=int, default=None, help="the planner's intra-op threads")
    parser.add_argument("--pool", action="store_true", help="the worlds as one pool (serve_pool), one thread")
    args = parser.parse_args()
    endpoint = free_endpoint()
    server_profiles: list[cProfile.Profile] = []
    outbox_profiles: list[cProfile.Profile] = []
    world_profiles: list[cProfile.Profile] = []
    planner = make_planner(args.planner, runtime=PlannerRuntime(threads=args.planner_threads))
    server = Server(ServerSettings(listen=[endpoint], planner=args.planner), planner)
    server._loop = profiled(server._loop, server_profiles)  # the loop thread and the outbox's are the server side
    send = Outbox._run

    def profiled_send(outbox: Outbox) -> None:
        profiled(lambda: send(outbox), outbox_profiles)()

    Outbox._run = profiled_send
    hellos = world_hellos("profile", args.worlds, WorldHello(world_id="unset"), pool=args.pool)
    report, done, _ = collecting_report(False, args.episodes)
    vehicle = WorldHello(world_id="x").vehicle
    options = ClientOptions(connect=[endpoint])
    with server:
        started = time.perf_counter()
        if args.pool:
            pool = WorldPool(len(hellos), vehicle, DynamicEgo(vehicle))

            def run_pool() -> None:
                serve_pool(hellos, options, pool, "all", 0, range_source(args.episodes), report)

            profiled(run_pool, world_profiles)()
        else:
            serve_worlds(
                hellos,
                options,
                lambda: MockWorld(ego_model=DynamicEgo(vehicle)),
                "all",
                0,
                profiled_source(range_source(args.episodes), world_profiles),
                report,
            )
        wall_s = time.perf_counter() - started
    steps = sum(m.steps for m in done)
    print(f"{args.planner}: {steps} steps in {wall_s:.1f} s ({steps / wall_s:.1f} steps/s), {args.worlds} worlds")
    sides = (("server loop", server_profiles), ("server outbox", outbox_profiles), ("worlds", world_profiles))
    for side, profiles in sides:
        print(f"===== {side}: by own time\n{top(profiles, 'tottime', args.top)}")
        print(f"===== {side}: by cumulative time\n{top(profiles, 'cumulative', args.top)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
