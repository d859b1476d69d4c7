"""The driving metrics' share of an evaluation's wall time (model.evaluation.driving: the trace the episode loop
records and the terms computed from it at each episode's end, and the summary with its bootstrap).

Two figures, both against a tree without the metrics in the same run, rounds alternating so that both see the
same machine load:
- ``in-process``: ``--episodes`` of the suite with ``--planner`` in this process (``world.loop.run_local_episode``,
  no server: the loop's fastest form, so the metrics' largest share), timed as they are and with the trace and
  the terms switched off (the episode loop of a tree without them); with ``--paired`` each episode runs both ways
  in turn (the first of the two alternating), so that load from other processes falls on both alike (a machine
  shared with other work moves the 10-episode blocks' ratios by several per cent);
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
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from model.files import atomic_write

ROOT = Path(__file__).resolve().parents[1]


def _nothing(*args: object) -> None:
    """What the metrics' calls do when they are switched off."""


@contextmanager
def _metrics(on: bool) -> Iterator[None]:
    """The driving metrics as they are, or switched off (the trace not recorded, no terms)."""
    import world.loop as loop
    from model.evaluation.driving import TraceRecorder

    saved = loop.driving_terms, TraceRecorder.add, TraceRecorder.trace
    if not on:
        loop.driving_terms = _nothing  # type: ignore[assignment]
        TraceRecorder.add = _nothing  # type: ignore[method-assign,assignment]
        TraceRecorder.trace = _nothing  # type: ignore[method-assign,assignment]
    try:
        yield
    finally:
        loop.driving_terms, TraceRecorder.add, TraceRecorder.trace = saved  # type: ignore[method-assign]


def in_process(episodes: int, planner_name: str, metrics: bool) -> float:
    """Seconds for ``episodes`` local episodes of the suite, with or without the driving metrics."""
    return in_process_paired(episodes, planner_name, (metrics,))[metrics]


def in_process_paired(episodes: int, planner_name: str, ways: tuple[bool, ...] = (False, True)) -> dict[bool, float]:
    """Seconds for ``episodes`` local episodes of the suite run each of ``ways`` (metrics on or off), episode by
    episode in turn (the order reversed every other episode), and each way's result built at the end."""
    from model.evaluation.episodes import EpisodeMetrics
    from model.evaluation.result import EvalResult, RunSettings
    from model.planners.registry import make_planner
    from world.loop import run_local_episode
    from world.scenarios import episode_spec
    from world.sim import MockWorld

    world, planner = MockWorld(), make_planner(planner_name)
    spent: dict[bool, float] = dict.fromkeys(ways, 0.0)
    done: dict[bool, list[EpisodeMetrics]] = {way: [] for way in ways}
    for i in range(episodes):
        for way in ways if i % 2 == 0 else ways[::-1]:
            with _metrics(way):
                started = time.perf_counter()
                done[way].append(run_local_episode(world, planner, *episode_spec("all", 0, i), i))
                spent[way] += time.perf_counter() - started
    for way in ways:
        started = time.perf_counter()
        EvalResult.build(planner_name, RunSettings(scenario="all", seed=0), done[way])
        spent[way] += time.perf_counter() - started
    return spent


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
    parser.add_argument("--paired", action="store_true", help="in-process: each episode both ways in turn")
    parser.add_argument("--baseline-tree", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    report: dict[str, object] = {"episodes": args.episodes, "planner": args.planner, "rounds": args.rounds}
    on, off = [], []
    for _ in range(args.rounds):
        if args.paired:
            spent = in_process_paired(args.episodes, args.planner)
            off.append(spent[False])
            on.append(spent[True])
        else:
            off.append(in_process(args.episodes, args.planner, metrics=False))
            on.append(in_process(args.episodes, args.planner, metrics=True))
    share = statistics.median(a / b - 1.0 for a, b in zip(on, off, strict=True))
    print(
        f"in-process{' (paired)' if args.paired else ''}, {args.episodes} episodes of {args.planner}: with metrics "
        f"median {statistics.median(on):.2f} s "
        f"{[round(x, 2) for x in on]}, without {statistics.median(off):.2f} s {[round(x, 2) for x in off]}: "
        f"+{100 * share:.1f} % (median of the rounds' ratios)"
    )
    report |= {"in_process_with_s": on, "in_process_without_s": off, "in_process_added_fraction": share}
    report |= {"in_process_paired": args.paired}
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
