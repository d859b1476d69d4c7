"""The mock world's own step, without Zenoh or a server: CPU time per step of ``MockWorld.observation`` +
``apply`` + the Observation's wire encoding (what a world process spends per step besides waiting), with the
constant-velocity planner's action (or ``--planner``'s) computed in-process and not counted. Each round also
hashes every encoded Observation (its protocol version blanked) and every episode's metrics: the digests of both
trees must be equal (outcomes bit-identical), else the bench exits 1.

``--baseline-tree DIR`` (a checkout of an earlier commit): rounds alternate between DIR's code and this tree's,
each round in a fresh process, so both see the same machine load; the ratio of the medians is printed.
``--pool K [K ...]``: this tree's rounds run the same episodes through a ``world.pool.WorldPool`` of K slots
instead (episodes take slots as they free, as a world process would; every slot steps in one ``apply``), each K
in the same round as the baseline; the digest hashes each episode's observations and metrics in episode order, so
it is the single world's digest whatever K (and the baseline tree's, which has no pool). Also printed per K:
``arrays``, the CPU per world step of ``observation_arrays`` + ``apply`` (what a batched wire message would cost
the world besides its encoding).
``--instructions``: also count, under valgrind's callgrind, the instructions per step of each tree (the
episodes' whole loop, planner and resets included, less a run of no episodes): a figure the machine's load
does not move, for machines without performance counters.

    python bench/bench_world_step.py --episodes 5 --rounds 5 --baseline-tree /tmp/old --json out/bench_world_step.json
"""

import argparse
import hashlib
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from model.evaluation.episodes import EpisodeMetrics
    from model.scene import RoadMap
    from unity_protocol.messages import Observation

# The episode's outcome, in fields every tree's EpisodeMetrics has (later trees add fields, e.g. braked_steps).
_OUTCOME = {"scenario", "seed", "episode_id", "steps", "miles", "collisions"}


def _versionless(observation: "Observation") -> bytes:
    """The observation's encoding with its protocol version blanked (not timed): the digest compares the numbers
    of two trees whose protocol versions differ (1.3.0 before issue 30's batches, 1.4.0 after)."""
    from unity_protocol.codec import encode

    return encode(observation.model_copy(update={"protocol_version": ""}))


def _outcome(metrics: "EpisodeMetrics") -> bytes:
    return json.dumps(metrics.model_dump(include=_OUTCOME), sort_keys=True).encode()


def measure(episodes: int, planner_name: str = "constant-velocity") -> tuple[float, float, str]:
    """CPU ms per world step (observation, encode, apply) and of its ``apply`` alone (traffic, ego, collisions)
    over the suite's first ``episodes`` episodes, and a digest of every encoded observation and every episode's
    metrics (not timed)."""
    from bridge.convert import road_map_from_message
    from model.planners.registry import make_planner
    from unity_protocol.codec import encode
    from world.loop import plan_action
    from world.scenarios import episode_spec
    from world.sim import MockWorld

    world, planner, spent, applying, steps = MockWorld(), make_planner(planner_name), 0.0, 0.0, 0
    digest = hashlib.sha256()
    for episode in range(episodes):
        world.reset(*episode_spec("all", 0, episode), episode)
        road_map = road_map_from_message(world.map_message("bench"))
        while not world.done:
            started = time.process_time()
            observation = world.observation("bench")
            encode(observation)  # timed: what the world process sends
            spent += time.process_time() - started
            digest.update(_versionless(observation))
            action = plan_action(planner, observation, road_map)
            started = time.process_time()
            world.apply(action)
            applied = time.process_time() - started
            spent += applied
            applying += applied
            steps += 1
        digest.update(_outcome(world.episode_metrics))
    return 1000.0 * spent / max(steps, 1), 1000.0 * applying / max(steps, 1), digest.hexdigest()


def measure_pool(episodes: int, planner_name: str, size: int) -> tuple[float, float, float, str]:
    """``measure`` through a pool of ``size`` slots: CPU ms per world step of (observation, encode, apply), of
    ``apply`` alone, and of ``observation_arrays`` + ``apply``; the digest is ``measure``'s (each episode's
    observations and metrics, in episode order)."""
    from bridge.convert import road_map_from_message
    from model.planners.registry import make_planner
    from unity_protocol.codec import encode
    from world.loop import plan_action
    from world.pool import WorldPool
    from world.scenarios import episode_spec

    pool, planner = WorldPool(size), make_planner(planner_name)
    spent = applying = arrays = 0.0
    steps, upcoming, flushed = 0, iter(range(episodes)), 0
    running: dict[int, tuple[int, RoadMap]] = {}  # slot -> (episode, road map)
    wires: dict[int, list[bytes]] = {}  # episode -> its encoded observations and, once ended, its metrics
    finished: set[int] = set()
    digest = hashlib.sha256()

    def start(slot: int) -> None:
        episode = next(upcoming, None)
        if episode is None:
            pool.release(slot)
            return
        pool.reset(slot, *episode_spec("all", 0, episode), episode)
        running[slot], wires[episode] = (episode, road_map_from_message(pool.map_message(slot, "bench"))), []

    for slot in range(size):
        start(slot)
    while running:
        actions = {}
        started = time.process_time()
        observations = {slot: pool.observation(slot, "bench") for slot in running}
        for observation in observations.values():
            encode(observation)  # timed: what the world process sends
        spent += time.process_time() - started
        for slot, observation in observations.items():
            wires[running[slot][0]].append(_versionless(observation))
            actions[slot] = plan_action(planner, observation, running[slot][1])
        started = time.process_time()
        pool.observation_arrays(list(actions))
        arrays += time.process_time() - started
        started = time.process_time()
        pool.apply(actions)
        applied = time.process_time() - started
        spent, applying, arrays, steps = spent + applied, applying + applied, arrays + applied, steps + len(actions)
        for slot in [slot for slot in actions if pool.done(slot)]:
            episode = running.pop(slot)[0]
            wires[episode].append(_outcome(pool.episode_metrics(slot)))
            finished.add(episode)
            start(slot)
        while flushed in finished:  # episodes end out of order: hash them in episode order
            for wire in wires.pop(flushed):
                digest.update(wire)
            flushed += 1
    per_step = 1000.0 / max(steps, 1)
    return spent * per_step, applying * per_step, arrays * per_step, digest.hexdigest()


def one_round(tree: Path | None, episodes: int, planner: str, pool: int = 0) -> tuple[float, float, float, str]:
    """(step ms, apply ms, arrays ms (NaN without a pool), digest) of a fresh process on ``tree``'s code."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import bench_world_step as b; "
    call = f"b.measure_pool({episodes}, {planner!r}, {pool})" if pool else f"b.measure({episodes}, {planner!r})"
    code += f"print(*{call})"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree or Path.cwd(), check=True, capture_output=True)
    fields = out.stdout.decode().split()
    ms, apply_ms, digest = float(fields[-4 if pool else -3]), float(fields[-3 if pool else -2]), fields[-1]
    return ms, apply_ms, float(fields[-2]) if pool else float("nan"), digest


def instructions_per_step(tree: Path | None, episodes: int, planner: str) -> float:
    """callgrind's instruction count of ``measure(episodes)`` less that of ``measure(0)``, per step."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", **({"PYTHONPATH": str(tree)} if tree is not None else {})}
    counts = []
    for run in (0, episodes):
        code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import bench_world_step as b; "
        code += f"b.measure({run}, {planner!r})"
        command = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, "-c", code]
        out = subprocess.run(command, env=env, cwd=tree or Path.cwd(), check=True, capture_output=True, text=True)
        collected = re.search(r"Collected : (\d+)", out.stderr)
        if collected is None:
            raise RuntimeError(f"no instruction count from callgrind: {out.stderr[-500:]}")
        counts.append(int(collected.group(1)))
    return (counts[1] - counts[0]) / _steps(episodes)


def _steps(episodes: int) -> int:
    from world.scenarios import episode_spec, make_scenario
    from world.sim import DT_S

    return sum(round(make_scenario(*episode_spec("all", 0, e)).duration_s / DT_S) for e in range(episodes))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--planner", default="constant-velocity", help="the in-process planner (not timed)")
    parser.add_argument("--baseline-tree", type=Path)
    parser.add_argument("--pool", type=int, nargs="+", default=[], metavar="K", help="this tree through pools of K")
    parser.add_argument("--instructions", action="store_true", help="also count instructions per step (valgrind)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    runs = {"now": 0} if not args.pool else {f"pool {size}": size for size in args.pool}
    rounds: dict[str, list[tuple[float, float, float, str]]] = {name: [] for name in ["baseline", *runs]}
    for _ in range(args.rounds):
        if args.baseline_tree:
            rounds["baseline"].append(one_round(args.baseline_tree, args.episodes, args.planner))
        for name, size in runs.items():
            rounds[name].append(one_round(None, args.episodes, args.planner, size))
    digests = {digest for runs_of in rounds.values() for *_, digest in runs_of}
    identical = len(digests) == 1
    report: dict[str, object] = {"benchmark": "world_step", "episodes": args.episodes, "planner": args.planner}
    report["digest"] = sorted(digests)
    for name in runs:
        for part, column in (("step", 0), ("apply", 1), ("arrays", 2)) if args.pool else (("step", 0), ("apply", 1)):
            now: list[float] = [float(run[column]) for run in rounds[name]]
            key = f"{name.replace(' ', '_')}_{part}"
            report[f"{key}_ms"] = now
            line = f"{name:8s} {part:6s}: median {statistics.median(now):.4f} ms CPU per world step"
            if args.baseline_tree and part != "arrays":  # arrays: the baseline has no such path
                before = [float(run[column]) for run in rounds["baseline"]]
                ratio = statistics.median(before) / statistics.median(now)
                report |= {f"baseline_{part}_ms": before, f"{key}_speedup": ratio}
                line += f"; baseline {statistics.median(before):.4f} ms: {ratio:.2f}x"
            print(line)
    print(f"digest: {' / '.join(sorted(digests))}")
    report["outcomes_identical"] = identical
    if args.instructions:
        trees = {"now": None} | ({"baseline": args.baseline_tree} if args.baseline_tree else {})
        counted = {name: instructions_per_step(tree, args.episodes, args.planner) for name, tree in trees.items()}
        report["instructions_per_step"] = counted
        line = ", ".join(f"{name} {count:,.0f}" for name, count in counted.items())
        versus = f"; {counted['baseline'] / counted['now']:.2f}x" if "baseline" in counted else ""
        print(f"instructions per step (callgrind, the whole loop): {line}{versus}")
    if args.json:
        from model.files import atomic_write

        atomic_write(args.json, json.dumps(report, indent=2) + "\n")
    print(f"outcomes: {'bit-identical across rounds and trees' if identical else 'DIFFER between rounds or trees'}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
