"""What the planner's time budget costs per batch: PlannerGuard with a budget (the call runs on its worker
thread, the server's loop waits for it) against no budget (called in the loop's thread), same planner,
same batch, measured round-robin in one run. The planner is constant-velocity (microseconds), so what is
measured is the guard: the hand-off to the worker thread and the checks of the result.

    python bench/bench_planner_guard.py --calls 3000 --json out/bench_planner_guard.json
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from model.files import atomic_write
from model.planners.base import PlanningInput
from model.planners.constant_velocity import ConstantVelocityPlanner
from model.scene import EMPTY_MAP, SceneFrame
from server.pipeline import PlannerGuard


def batch(size: int) -> list[PlanningInput]:
    scene = SceneFrame(
        ego_xy_m=np.zeros(2), ego_yaw_rad=0.0, ego_extent_m=np.array([4.5, 1.9]), ego_velocity_mps=np.array([10.0, 0.0])
    )
    return [PlanningInput(scene, EMPTY_MAP)] * size


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=3000, help="calls per guard and batch size")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    planner = ConstantVelocityPlanner()
    guards = {
        "no budget (inline)": PlannerGuard(planner, 0.0),
        "budget 2000 ms (worker thread)": PlannerGuard(planner, 2000.0),
    }
    figures = {}
    for size in (1, 16):
        inputs = batch(size)
        times_us: dict[str, list[float]] = {name: [] for name in guards}
        for _ in range(args.calls):
            for name, guard in guards.items():  # round-robin: both see the same machine load
                started = time.perf_counter()
                guard.plan(inputs)
                times_us[name].append((time.perf_counter() - started) * 1e6)
        row = {
            name: {"p50_us": float(np.percentile(t, 50)), "p99_us": float(np.percentile(t, 99))}
            for name, t in times_us.items()
        }
        inline, worker = row["no budget (inline)"], row["budget 2000 ms (worker thread)"]
        row["added_p50_us"] = worker["p50_us"] - inline["p50_us"]
        figures[f"batch_{size}"] = row
        print(
            f"batch {size:2d}: inline p50 {inline['p50_us']:6.1f} us p99 {inline['p99_us']:6.1f} us | worker thread "
            f"p50 {worker['p50_us']:6.1f} us p99 {worker['p99_us']:6.1f} us | the budget adds "
            f"{row['added_p50_us']:.1f} us at p50 ({args.calls} calls each)"
        )
    if args.json:
        atomic_write(args.json, (json.dumps({"calls": args.calls, **figures}, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
