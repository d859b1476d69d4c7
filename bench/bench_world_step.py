"""The mock world's own step, without Zenoh or a server: CPU time per step of ``MockWorld.observation`` +
``apply`` + the Observation's wire encoding (what a world process spends per step besides waiting), with the
constant-velocity planner's action (or ``--planner``'s) computed in-process and not counted. Each round also
hashes every encoded Observation and every episode's metrics: the digests of both trees must be equal (outcomes
bit-identical), else the bench exits 1.

``--baseline-tree DIR`` (a checkout of an earlier commit): rounds alternate between DIR's code and this tree's,
each round in a fresh process, so both see the same machine load; the ratio of the medians is printed.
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

# The episode's outcome, in fields every tree's EpisodeMetrics has (later trees add fields, e.g. braked_steps).
_OUTCOME = {"scenario", "seed", "episode_id", "steps", "miles", "collisions"}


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
            wire = encode(observation)
            spent += time.process_time() - started
            digest.update(wire)
            action = plan_action(planner, observation, road_map)
            started = time.process_time()
            world.apply(action)
            applied = time.process_time() - started
            spent += applied
            applying += applied
            steps += 1
        digest.update(json.dumps(world.episode_metrics.model_dump(include=_OUTCOME), sort_keys=True).encode())
    return 1000.0 * spent / max(steps, 1), 1000.0 * applying / max(steps, 1), digest.hexdigest()


def one_round(tree: Path | None, episodes: int, planner: str) -> tuple[float, float, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import bench_world_step as b; "
    code += f"print(*b.measure({episodes}, {planner!r}))"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree or Path.cwd(), check=True, capture_output=True)
    ms, apply_ms, digest = out.stdout.decode().split()[-3:]
    return float(ms), float(apply_ms), digest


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
    parser.add_argument("--instructions", action="store_true", help="also count instructions per step (valgrind)")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rounds: dict[str, list[tuple[float, float, str]]] = {"now": [], "baseline": []}
    for _ in range(args.rounds):
        if args.baseline_tree:
            rounds["baseline"].append(one_round(args.baseline_tree, args.episodes, args.planner))
        rounds["now"].append(one_round(None, args.episodes, args.planner))
    identical = len({digest for runs in rounds.values() for _, _, digest in runs}) == 1
    report: dict[str, object] = {"benchmark": "world_step", "episodes": args.episodes, "planner": args.planner}
    for part, column in (("step", 0), ("apply", 1)):
        now = [run[column] for run in rounds["now"]]
        report[f"{part}_ms"] = now
        print(f"{part:5s} now:      median {statistics.median(now):.3f} ms CPU {[round(x, 3) for x in now]}")
        if args.baseline_tree:
            before = [run[column] for run in rounds["baseline"]]
            ratio = statistics.median(before) / statistics.median(now)
            paired = statistics.median(b / n for b, n in zip(before, now, strict=True))
            report |= {f"baseline_{part}_ms": before, f"{part}_speedup": ratio, f"{part}_speedup_paired": paired}
            print(
                f"{part:5s} baseline: median {statistics.median(before):.3f} ms {[round(x, 3) for x in before]}; "
                f"{ratio:.2f}x (median of the rounds' own ratios {paired:.2f}x)"
            )
    report["outcomes_identical"] = identical
    if args.instructions:
        trees = {"now": None} | ({"baseline": args.baseline_tree} if args.baseline_tree else {})
        counted = {name: instructions_per_step(tree, args.episodes, args.planner) for name, tree in trees.items()}
        report["instructions_per_step"] = counted
        line = ", ".join(f"{name} {count:,.0f}" for name, count in counted.items())
        ratio = f"; {counted['baseline'] / counted['now']:.2f}x" if "baseline" in counted else ""
        print(f"instructions per step (callgrind, the whole loop): {line}{ratio}")
    if args.json:
        from model.files import atomic_write

        atomic_write(args.json, json.dumps(report, indent=2) + "\n")
    print(f"outcomes: {'bit-identical across rounds and trees' if identical else 'DIFFER between rounds or trees'}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
