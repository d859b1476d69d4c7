"""Does a network planner's plan depend on the batch it is computed in? The server batches whatever
arrived together, so a batch-dependent plan would make closed-loop outcomes depend on the number of
worlds. Plans of real suite inputs (first frames of episodes 0..N-1), one at a time against in batches
of 2, 4, 8 and 16, for each backend; prints the largest difference and how many plans are bit-identical.
With ``--threads 1,2`` it also compares ONNX Runtime's plans with each intra-op thread count against the first
(batches of 1 and 4): whether a run that changed ``--planner-threads`` midway could have changed an outcome.

    python bench/bench_batch_invariance.py --planner-threads 1 --json out/bench_batch_invariance.json
    python bench/bench_batch_invariance.py --checkpoint CKPT --threads 1,2
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bridge.convert import road_map_from_message
from model.files import atomic_write
from model.planners.base import planning_input
from model.planners.learned import NetworkPlanner
from model.planners.runtime import PlannerRuntime
from world.loop import LOCAL_WORLD_ID
from world.scenarios import episode_spec
from world.sim import MockWorld


def suite_inputs(planner: NetworkPlanner, count: int) -> list:
    world, inputs = MockWorld(), []
    for i in range(count):
        world.reset(*episode_spec("all", 0, i), i)
        inputs.append(planning_input(planner, world.scene(), road_map_from_message(world.map_message(LOCAL_WORLD_ID))))
    return inputs


def _difference_row(kind: str, batch: int, plans: np.ndarray, reference: np.ndarray, **fields: object) -> dict:
    difference = np.abs(plans - reference)
    identical = int((difference.max(axis=(1, 2)) == 0).sum())
    print(
        f"{kind} batch {batch:>2}: max |difference| {difference.max():.3e} (m or rad), "
        f"{identical}/{len(plans)} plans bit-identical"
    )
    return {
        **fields,
        "batch": batch,
        "max_abs_difference": float(difference.max()),
        "identical_plans": identical,
        "plans": len(plans),
    }


def _in_batches(planner: NetworkPlanner, inputs: list, batch: int) -> np.ndarray:
    return np.concatenate([planner.plan(inputs[k : k + batch]) for k in range(0, len(inputs), batch)])


def thread_rows(checkpoint: Path | None, inputs: list, threads: list[int]) -> list[dict]:
    """ONNX Runtime's plans with each thread count against those with ``threads[0]``, batch by batch."""
    plans: dict[int, dict[int, np.ndarray]] = {}
    for count in threads:
        planner = NetworkPlanner(checkpoint, backend="onnxruntime", runtime=PlannerRuntime(threads=count))
        plans[count] = {batch: _in_batches(planner, inputs, batch) for batch in (1, 4)}
    return [
        _difference_row(
            f"onnxruntime {count} threads against {threads[0]},",
            batch,
            got,
            plans[threads[0]][batch],
            backend="onnxruntime",
            threads=count,
            against_threads=threads[0],
        )
        for count in threads[1:]
        for batch, got in plans[count].items()
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped BCSSN")
    parser.add_argument("--inputs", type=int, default=16)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--threads", help="e.g. 1,2: also compare ONNX Runtime's plans across these thread counts")
    parser.add_argument(
        "--planner-threads", type=int, default=None, help="intra-op threads of the batch rows (default: all cores)"
    )
    args = parser.parse_args()
    rows, inputs = [], None
    runtime = PlannerRuntime(threads=args.planner_threads)
    for backend in ("onnxruntime", "torch"):
        planner = NetworkPlanner(args.checkpoint, backend=backend, runtime=runtime)
        inputs = inputs or suite_inputs(planner, args.inputs)
        single = _in_batches(planner, inputs, 1)
        for batch in (2, 4, 8, 16):
            rows.append(
                _difference_row(
                    f"{backend:>11} against 1,", batch, _in_batches(planner, inputs, batch), single, backend=backend
                )
            )
    if args.threads:
        rows += thread_rows(args.checkpoint, inputs, [int(n) for n in args.threads.split(",")])
    if args.json:
        atomic_write(args.json, json.dumps({"benchmark": "batch_invariance", "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
