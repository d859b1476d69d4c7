"""Closed-loop evaluation throughput: steps/s and miles/hour of real worlds over Zenoh, by planner and
number of worlds, beside the planner's own throughput at the same batch size (the loop's ceiling).

For each planner, one ``bcssn-sim serve`` process (planner threads set as ``eval`` sets them) and, for each
world count N, N mock worlds (threads, each its own WorldClient and MockWorld, spread over the world
processes ``eval`` would start, the worlds of a process on one Zenoh session as in ``serve_worlds``) that
run episodes of the suite back to back for ``--seconds`` from a common start time. Counted: the steps each
world finished inside the window and the metres its ego drove in them. Beside that whole-run figure, a steady
state one: the steps asked for after ``--warmup-seconds`` (every world's first map, the server's first batches
and the processes' warm-up lie before that mark), over the rest of the window.
Ratios are to the 1-world figure of the same planner in the same run. The ceiling is ``planner.plan`` on a
batch of N real inputs (rasters rendered beforehand for raster planners), timed in this process with the
same number of threads as the server and the same planner, so the same chunking of a batch into forward calls
(``BCSSN_PLANNER_MICRO_BATCH``, printed with the row).

    python bench/bench_eval.py --seconds 10 --worlds 1,4,16,64 --json out/bench_eval.json

``--planner-threads 1,2``: every row is measured with each server thread count in turn (the ratios are to the
first), so that thread counts share the machine's load.

``--baseline-tree DIR`` (a checkout of an earlier commit, e.g. ``git archive OLD | tar -x -C DIR``): every row
is measured twice, alternately, by this script, once on DIR's code (DIR first on the path of the bench, its
server and its world processes) and once on this tree's, each in a process of its own, so that before and after
share the machine's load and one measurement; the ratios after/before (whole run and steady state) are printed
per row. ``--rounds R`` measures every row R times (all world counts, then again) and prints each ratio and
their median: on a shared machine one pair of runs moves by 0.8x to 2x. DIR must have the ``bcssn_sim.run.closed_loop``
helpers this script imports (any tree since bench_eval.py).
"""

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridge.session import SharedSession
from model.evaluation.episodes import METRES_PER_MILE
from model.files import atomic_write

PLANNERS = ("constant-velocity", "expert", "bcssn")


class _TimeUp(Exception):
    """Raised from the world's act once the window has closed: it ends the episode in the middle."""


def _world_thread(session: SharedSession, world_id: str, window: "_Window", totals: list) -> None:
    from bridge.client import WorldClient
    from unity_protocol.messages import WorldHello
    from world.loop import run_episode
    from world.scenarios import episode_spec
    from world.sim import MockWorld

    world, steps, metres, steady_steps = MockWorld(), 0, 0.0, 0
    with WorldClient(WorldHello(world_id=world_id), shared_session=session) as client:
        time.sleep(max(0.0, window.start_at - time.time()))

        def act(observation):
            nonlocal steady_steps
            now = time.time()
            if now >= window.stop_at:
                raise _TimeUp
            steady_steps += now >= window.steady_at  # asked after the mark: it finishes inside the window
            return client.step(observation)

        episode = 0
        try:
            while True:
                scenario, seed = episode_spec("all", 0, episode)
                world.reset(scenario, seed, episode)
                client.send_map(world.map_message(world_id))
                run_episode(world, world_id, act)
                steps, metres, episode = steps + world.step, metres + _path_m(world), episode + 1
        except _TimeUp:
            steps, metres = steps + world.step, metres + _path_m(world)
    totals.append((steps, metres, steady_steps))


@dataclass(frozen=True)
class _Window:
    """Wall-clock marks (time.time(), shared by every world process): the whole run is start_at .. stop_at, its
    steady state steady_at .. stop_at, after every world's first map, the server's warm-up and the first batches."""

    start_at: float
    steady_at: float
    stop_at: float


def _path_m(world) -> float:
    path = np.asarray(world.ego_path_xy_m)
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def _world_process(endpoint: str, ids: list[str], window: _Window, out: "mp.Queue") -> None:
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        from bridge.pool_client import PoolClient  # noqa: F401 - a tree with pools steps its worlds as one
    except ImportError:  # a tree from before pools (protocol 1.4): a thread per world
        pass
    else:
        out.put(_pool_totals(endpoint, ids, window))
        return
    totals: list = []
    with SharedSession([endpoint]) as session:  # as serve_worlds: one session for the process's worlds
        threads = [threading.Thread(target=_world_thread, args=(session, i, window, totals)) for i in ids]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    out.put(totals)


def _pool_totals(endpoint: str, ids: list[str], window: _Window) -> list[tuple[int, float, int]]:
    """The process's worlds as one pool, as ``bcssn-sim world`` runs them (``serve_pool``: a WorldPool, one
    ObservationBatch per step): each world runs the suite's episodes from 0, as ``_world_thread``'s do."""
    from bridge.client import WorldClient
    from bridge.pool_client import PoolClient, connect_all
    from unity_protocol.messages import Action, WorldHello
    from world.pool import WorldPool
    from world.scenarios import episode_spec

    pool_id = f"{ids[0]}-pool"
    with SharedSession([endpoint]) as session:
        clients = [WorldClient(WorldHello(world_id=i, pool_id=pool_id), shared_session=session) for i in ids]
        for result in connect_all(clients):
            if isinstance(result, Exception):
                raise result
        pool, pool_client = WorldPool(len(ids)), PoolClient(pool_id, clients)
        episodes, steps, metres, steady = [0] * len(ids), [0] * len(ids), [0.0] * len(ids), [0] * len(ids)

        def start(k: int) -> None:
            scenario, seed = episode_spec("all", 0, episodes[k])
            pool.reset(k, scenario, seed, episodes[k])
            clients[k].send_map(pool.map_message(k, ids[k]))

        time.sleep(max(0.0, window.start_at - time.time()))
        for k in range(len(ids)):
            start(k)
        while (now := time.time()) < window.stop_at:
            answers = pool_client.step({k: pool.observation(k, world_id) for k, world_id in enumerate(ids)})
            actions = {k: a for k, a in answers.items() if isinstance(a, Action)}
            if len(actions) != len(ids):
                raise RuntimeError(f"refused: {[a for a in answers.values() if not isinstance(a, Action)][:2]}")
            pool.apply(actions)
            for k in range(len(ids)):
                steady[k] += now >= window.steady_at  # asked after the mark: it finished inside the window
                if pool.done(k):
                    _add_episode(pool, k, steps, metres)
                    episodes[k] += 1
                    start(k)
        for k in range(len(ids)):  # the episodes under way when the window closed, as far as they got
            _add_episode(pool, k, steps, metres)
        for client in clients:
            client.close()
    return list(zip(steps, metres, steady, strict=True))


def _add_episode(pool, slot: int, steps: list[int], metres: list[float]) -> None:
    metrics = pool.episode_metrics(slot)
    steps[slot] += metrics.steps
    metres[slot] += metrics.miles * METRES_PER_MILE


def closed_loop(endpoint: str, worlds: int, processes: int, seconds: float, warmup_s: float, tag: str) -> dict:
    ctx = mp.get_context("spawn")  # fork after zenoh.open deadlocks
    out = ctx.Queue()
    start_at = time.time() + 6.0 + 0.15 * worlds  # every process started and every world connected
    window = _Window(start_at, start_at + warmup_s, start_at + seconds)
    groups = [list(range(k, worlds, processes)) for k in range(processes)]
    procs = [
        ctx.Process(target=_world_process, args=(endpoint, [f"{tag}-{i}" for i in g], window, out)) for g in groups
    ]
    for p in procs:
        p.start()
    totals = [t for _ in procs for t in out.get(timeout=300 + seconds)]
    for p in procs:
        p.join()
    steps, metres, steady = (sum(column) for column in zip(*totals, strict=True))
    return {
        "worlds": worlds,
        "world_processes": processes,
        "steps": steps,
        "steps_per_s": steps / seconds,
        "steady_steps": steady,
        "steady_seconds": seconds - warmup_s,
        "steady_steps_per_s": steady / (seconds - warmup_s),
        "fewest_steps_of_a_world": min(s for s, _, _ in totals),
        "miles_per_hour": metres / METRES_PER_MILE / seconds * 3600.0,
    }


def forward_ceiling(planner_name: str, batch: int, seconds: float, threads: int) -> float:
    """planner.plan calls per second times the batch, with ``threads`` intra-op threads: inputs from the
    suite's first frames."""
    from bridge.convert import road_map_from_message
    from model.planners.base import planning_input
    from model.planners.registry import make_planner
    from world.loop import LOCAL_WORLD_ID
    from world.scenarios import episode_spec
    from world.sim import MockWorld

    try:
        from model.planners.runtime import PlannerRuntime

        planner = make_planner(planner_name, runtime=PlannerRuntime(threads=threads))
    except ImportError:  # a baseline tree from before PlannerRuntime reads its threads from the environment
        os.environ["BCSSN_PLANNER_THREADS"] = str(threads)
        planner = make_planner(planner_name)
    world, inputs = MockWorld(), []
    for i in range(batch):
        world.reset(*episode_spec("all", 0, i), i)
        inputs.append(planning_input(planner, world.scene(), road_map_from_message(world.map_message(LOCAL_WORLD_ID))))
    planner.plan(inputs)
    calls, started = 0, time.perf_counter()
    while calls < 2 or time.perf_counter() - started < seconds:
        planner.plan(inputs)
        calls += 1
    return calls * batch / (time.perf_counter() - started)


def measure_row(planner: str, worlds: int, args: argparse.Namespace, threads: int | None = None) -> dict:
    """One planner and world count on this tree's code: a server, its worlds, and the forward ceiling; the
    server's planner threads ``threads`` (None: what eval sets, the cores the world processes leave)."""
    try:
        from bcssn_sim.run.config import default_planner_threads, default_world_processes
        from bcssn_sim.run.processes import child_env, cli_command, serving
        from bridge.endpoints import free_endpoint
    except ImportError:  # a baseline tree from before the run package
        from server.closed_loop import _child_env as child_env  # type: ignore[no-redef]
        from server.closed_loop import (
            cli_command,
            default_planner_threads,
            default_world_processes,
            free_endpoint,
            serving,
        )

    processes = args.world_processes or default_world_processes(worlds)
    threads = threads or default_planner_threads(processes)
    env = child_env(OMP_NUM_THREADS=str(threads), BCSSN_PLANNER_THREADS=str(threads))
    endpoint = free_endpoint()
    with serving(
        cli_command("serve", "--listen", endpoint, "--planner", planner, "--no-record", "--log-level", "WARNING"),
        env,
    ):
        row = closed_loop(endpoint, worlds, processes, args.seconds, args.warmup_seconds, f"bench-{planner}-{worlds}")
    row["planner_threads"] = threads
    row["planner_micro_batch"] = _micro_batch()
    row["planner_device"] = os.environ.get("BCSSN_PLANNER_DEVICE", "cpu")  # the server's, by inheritance
    if args.ceiling_seconds > 0:
        row["ceiling_steps_per_s"] = forward_ceiling(planner, worlds, args.ceiling_seconds, threads)
        row["of_ceiling"] = row["steps_per_s"] / row["ceiling_steps_per_s"]
        row["steady_of_ceiling"] = row["steady_steps_per_s"] / row["ceiling_steps_per_s"]
    return row


def _micro_batch() -> int | None:
    """The rasters per forward call of a network planner: the default PlannerRuntime's, which the ceiling's planner
    and the server's (given no micro-batch setting) take; None: a tree from before micro-batching."""
    try:
        from model.planners.runtime import PlannerRuntime
    except ImportError:  # a tree from before PlannerRuntime: the environment variable
        try:
            from model.planners.base import planner_micro_batch  # type: ignore[attr-defined]
        except ImportError:
            return None
        return planner_micro_batch()
    return PlannerRuntime().micro_batch


def measure_in_tree(tree: Path, planner: str, worlds: int, args: argparse.Namespace) -> dict:
    """The same row measured by this script on ``tree``'s code (``tree`` first on the path of this process and of
    the server and world processes it starts), in a process of its own: one measurement for old and new code."""
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "row.json"
        command = [
            sys.executable,
            str(Path(__file__).resolve()),
            "--planners",
            planner,
            "--worlds",
            str(worlds),
        ]
        command += ["--seconds", str(args.seconds), "--warmup-seconds", str(args.warmup_seconds)]
        command += ["--ceiling-seconds", str(args.ceiling_seconds), "--json", str(out)]
        if args.world_processes:
            command += ["--world-processes", str(args.world_processes)]
        if args.planner_threads:
            command += ["--planner-threads", args.planner_threads]
        env = {**os.environ, "PYTHONPATH": str(tree)}
        subprocess.run(command, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
        return json.loads(out.read_text())["planners"][planner][0]  # one row: one world count, one round


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="closed-loop window per world count")
    parser.add_argument(
        "--warmup-seconds", type=float, default=4.0, help="the steady-state figure counts steps after this mark"
    )
    parser.add_argument("--ceiling-seconds", type=float, default=3.0, help="0: no forward ceiling")
    parser.add_argument("--worlds", default="1,4,16,64")
    parser.add_argument("--planners", default=",".join(PLANNERS))
    parser.add_argument("--world-processes", type=int, default=None, help="default: what eval picks for N worlds")
    parser.add_argument("--baseline-tree", type=Path, help="also measure each row on this checkout, alternately")
    parser.add_argument("--rounds", type=int, default=1, help="measure every row this many times (with the baseline)")
    parser.add_argument(
        "--planner-threads",
        default=None,
        help="comma list: measure every row with each of these server planner thread counts (ratios to the first); "
        "default: what eval sets",
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if not 0.0 <= args.warmup_seconds < args.seconds:
        parser.error(f"--warmup-seconds must be in [0, --seconds), got {args.warmup_seconds}")
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {args.rounds}")
    counts = [int(n) for n in args.worlds.split(",")]
    thread_counts: list[int | None] = (
        [None] if args.planner_threads is None else [int(t) for t in args.planner_threads.split(",")]
    )
    if args.baseline_tree and len(thread_counts) > 1:
        parser.error("with --baseline-tree, --planner-threads takes one count (both trees run with it)")
    report: dict = {
        "benchmark": "eval",
        "cpus": os.cpu_count(),
        "seconds": args.seconds,
        "warmup_seconds": args.warmup_seconds,
        "planners": {},
    }
    if args.baseline_tree:
        report["baseline_tree"] = str(args.baseline_tree)
        report["baseline"] = {}
    for planner in args.planners.split(","):
        rows, before = [], []
        for round_ in range(args.rounds):  # rounds outermost: a row's rounds lie minutes apart, under other loads
            for worlds in counts:
                if args.baseline_tree:
                    before.append({**measure_in_tree(args.baseline_tree, planner, worlds, args), "round": round_})
                for threads in thread_counts:  # alternately, so that each count meets the same load
                    rows.append({**measure_row(planner, worlds, args, threads), "round": round_})
                if before:
                    print(_versus(planner, rows[-1], before[-1]), flush=True)
        for row in rows:
            first = next(
                r for r in rows if r["round"] == row["round"] and r["planner_threads"] == row["planner_threads"]
            )
            row["steps_per_s_vs_1_world"] = row["steps_per_s"] / first["steps_per_s"]
            fewest = next(r for r in rows if r["round"] == row["round"] and r["worlds"] == row["worlds"])
            row["steps_per_s_vs_first_threads"] = row["steps_per_s"] / fewest["steps_per_s"]
            print(_row_line(planner, row), flush=True)
        if before:
            for worlds in counts:
                print(_median_ratios(planner, [r for r in rows if r["worlds"] == worlds]), flush=True)
        report["planners"][planner] = rows
        if before:
            report["baseline"][planner] = before
    if args.json:
        atomic_write(args.json, json.dumps(report, indent=2) + "\n")
    return 0


def _versus(planner: str, row: dict, before: dict) -> str:
    """after / before for the whole run and for its steady state; sets the ratios in ``row``."""
    row["vs_baseline"] = row["steps_per_s"] / before["steps_per_s"]
    row["steady_vs_baseline"] = row["steady_steps_per_s"] / before["steady_steps_per_s"]
    return (
        f"{planner:>18} {row['worlds']:>3} worlds: baseline {before['steps_per_s']:8.1f} steps/s, "
        f"now {row['steps_per_s']:8.1f} ({row['vs_baseline']:.2f}x); steady state: baseline "
        f"{before['steady_steps_per_s']:8.1f}, now {row['steady_steps_per_s']:8.1f} ({row['steady_vs_baseline']:.2f}x)"
    )


def _median_ratios(planner: str, rounds: list[dict]) -> str:
    whole = [r["vs_baseline"] for r in rounds]
    steady = [r["steady_vs_baseline"] for r in rounds]
    return (
        f"{planner:>18} {rounds[0]['worlds']:>3} worlds, {len(rounds)} round(s): now / baseline median "
        f"{np.median(whole):.2f}x (each {', '.join(f'{x:.2f}' for x in whole)}), steady state median "
        f"{np.median(steady):.2f}x (each {', '.join(f'{x:.2f}' for x in steady)})"
    )


def _row_line(planner: str, row: dict) -> str:
    ceiling = (
        f"; plan() at batch {row['worlds']} (the server's planner, micro-batch {row.get('planner_micro_batch') or '-'}"
        f" for networks): {row['ceiling_steps_per_s']:8.1f} steps/s "
        f"({row['of_ceiling']:.0%} reached, steady {row['steady_of_ceiling']:.0%})"
        if "ceiling_steps_per_s" in row
        else ""
    )
    return (
        f"{planner:>18} {row['worlds']:>3} worlds / {row['world_processes']} proc / {row['planner_threads']} planner "
        f"thread(s), round {row['round']}: {row['steps_per_s']:8.1f} steps/s in {row['steps']} steps "
        f"({row['steps_per_s_vs_1_world']:.2f}x 1 world, {row['steps_per_s_vs_first_threads']:.2f}x the first "
        "thread count), "
        f"steady {row['steady_steps_per_s']:8.1f} steps/s in {row['steady_steps']} steps over the last "
        f"{row['steady_seconds']:g} s, {row['miles_per_hour']:7.1f} mi/h, "
        f"fewest steps of a world {row['fewest_steps_of_a_world']}{ceiling}"
    )


if __name__ == "__main__":
    sys.exit(main())
