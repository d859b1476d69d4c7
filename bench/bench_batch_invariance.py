"""Does a network planner's plan depend on the batch it is computed in? The server batches whatever
arrived together, so a batch-dependent plan would make closed-loop outcomes depend on the number of
worlds. Plans of real suite inputs (first frames of episodes 0..N-1), one at a time against in batches
of 2, 4, 8 and 16, for each backend; prints the largest difference and how many plans are bit-identical.

    BCSSN_PLANNER_THREADS=1 python bench/bench_batch_invariance.py --json out/bench_batch_invariance.json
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
from world.loop import LOCAL_WORLD_ID
from world.scenarios import episode_spec
from world.sim import MockWorld


def suite_inputs(planner: NetworkPlanner, count: int) -> list:
    world, inputs = MockWorld(), []
    for i in range(count):
        world.reset(*episode_spec("all", 0, i), i)
        inputs.append(planning_input(planner, world.scene(), road_map_from_message(world.map_message(LOCAL_WORLD_ID))))
    return inputs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped BCSSN")
    parser.add_argument("--inputs", type=int, default=16)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows, inputs = [], None
    for backend in ("onnxruntime", "torch"):
        planner = NetworkPlanner(args.checkpoint, backend=backend)
        inputs = inputs or suite_inputs(planner, args.inputs)
        single = np.concatenate([planner.plan([x]) for x in inputs])
        for batch in (2, 4, 8, 16):
            batched = np.concatenate([planner.plan(inputs[k : k + batch]) for k in range(0, len(inputs), batch)])
            difference = np.abs(batched - single)
            rows.append(
                {
                    "backend": backend,
                    "batch": batch,
                    "max_abs_difference": float(difference.max()),
                    "identical_plans": int((difference.max(axis=(1, 2)) == 0).sum()),
                    "plans": len(inputs),
                }
            )
            print(
                f"{backend:>11} batch {batch:>2} against 1: max |difference| {difference.max():.3e} "
                f"(m or rad), {rows[-1]['identical_plans']}/{len(inputs)} plans bit-identical"
            )
    if args.json:
        atomic_write(args.json, json.dumps({"benchmark": "batch_invariance", "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
