"""The driving metrics' share of an evaluation's wall time (model.evaluation.driving: the trace the episode loop
records and the terms computed from it at each episode's end, and the summary with its bootstrap).

Two figures, both against a tree without the metrics in the same run, rounds alternating so that both see the
same machine load:
- ``in-process``: ``--episodes`` of the suite with ``--planner`` in this process (``world.loop.run_local_episode``,
  no server: the loop's fastest form, so the metrics' largest share), timed as they are and with the trace and
  the terms switched off (the episode loop of a tree without them);
- ``--baseline-tree DIR`` (a checkout of the commit before the metrics: ``git archive OLD | tar -x -C DIR``):
  ``bcssn-sim eval --planner P --episodes N`` run by DIR's code and by this tree's, alternately; the wall time is
  the result's own ``wall_s`` (the episodes over the server, without the processes' start).

    python bench/bench_metrics.py --episodes 20 --rounds 3 --baseline-tree /tmp/before --json out/bench_metrics.json
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from model.files import atomic_write

ROOT = Path(__file__).resolve().parents[1]


def in_process(episodes: int, planner_name: str, metrics: bool) -> float:
    """Seconds for ``episodes`` local episodes of the suite, with or without the driving metrics."""
    import world.loop as loop
    from model.evaluation.driving import TraceRecorder
    from model.evaluation.result import EvalResult, RunSettings
    from model.planners.registry import make_planner
    from world.scenarios import episode_spec
    from world.sim import MockWorld

    saved = loop.driving_terms, TraceRecorder.add, TraceRecorder.trace
    if not metrics:
        loop.driving_terms = lambda trace: None  # type: ignore[assignment,return-value]
        TraceRecorder.add = lambda self, observation: None  # type: ignore[method-assign]
        TraceRecorder.trace = lambda self, road_map: None  # type: ignore[method-assign,assignment,return-value]
    try:
        world, planner = MockWorld(), make_planner(planner_name)
        started = time.perf_counter()
        done = [loop.run_local_episode(world, planner, *episode_spec("all", 0, i), i) for i in range(episodes)]
        EvalResult.build(planner_name, RunSettings(scenario="all", seed=0), done)
        return time.perf_counter() - started
    finally:
        loop.driving_terms, TraceRecorder.add, TraceRecorder.trace = saved  # type: ignore[method-assign]


def eval_wall_s(tree: Path, planner: str, episodes: int) -> float:
    """The ``wall_s`` of ``bcssn-sim eval`` run by ``tree``'s code."""
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "eval.json"
        env = {**os.environ, "PYTHONPATH": str(tree), "BCSSN_PLANNER_BUDGET_MS": "600000"}
        command = [sys.executable, "-m", "bcssn_sim.cli", "eval", "--planner", planner, "--episodes", str(episodes)]
        command += ["--no-record", "--json", str(out)]
        subprocess.run(command, cwd=tree, env=env, check=True, capture_output=True, timeout=3600)
        return float(json.loads(out.read_text())["wall_s"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--planner", default="expert", help="in-process planner (expert: the cheapest steps)")
    parser.add_argument("--eval-planner", default="bcssn", help="the planner of the eval runs (--baseline-tree)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--baseline-tree", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    report: dict[str, object] = {"episodes": args.episodes, "planner": args.planner, "rounds": args.rounds}
    on, off = [], []
    for _ in range(args.rounds):
        off.append(in_process(args.episodes, args.planner, metrics=False))
        on.append(in_process(args.episodes, args.planner, metrics=True))
    share = statistics.median(a / b - 1.0 for a, b in zip(on, off, strict=True))
    print(
        f"in-process, {args.episodes} episodes of {args.planner}: with metrics median {statistics.median(on):.2f} s "
        f"{[round(x, 2) for x in on]}, without {statistics.median(off):.2f} s {[round(x, 2) for x in off]}: "
        f"+{100 * share:.1f} % (median of the rounds' ratios)"
    )
    report |= {"in_process_with_s": on, "in_process_without_s": off, "in_process_added_fraction": share}
    if args.baseline_tree:
        now, before = [], []
        for _ in range(args.rounds):
            before.append(eval_wall_s(args.baseline_tree.resolve(), args.eval_planner, args.eval_episodes))
            now.append(eval_wall_s(ROOT, args.eval_planner, args.eval_episodes))
        added = statistics.median(a / b - 1.0 for a, b in zip(now, before, strict=True))
        print(
            f"eval --planner {args.eval_planner} --episodes {args.eval_episodes}: this tree median "
            f"{statistics.median(now):.2f} s {[round(x, 2) for x in now]}, baseline tree "
            f"{statistics.median(before):.2f} s {[round(x, 2) for x in before]}: {100 * added:+.1f} % "
            "(median of the rounds' ratios)"
        )
        report |= {
            "eval_planner": args.eval_planner,
            "eval_episodes": args.eval_episodes,
            "eval_wall_s": now,
            "baseline_eval_wall_s": before,
            "eval_added_fraction": added,
        }
    if args.json:
        atomic_write(args.json, json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
