"""What the safety layer costs per plan, on the states a planner really visits: the inner planner alone
against the same planner wrapped in model.planners.safety.SafetyLayer, on the same batches, measured
round-robin in one run (both see the same machine load).

The inputs are the PlanningInputs of real mock-world episodes (episode i of the suite from --seed, driven
in this process by the wrapped planner, so the states are those the safety rows of the table visit). Each
batch is then timed with the inner planner and with the layer; the difference is the layer's own cost:
the collision and feasibility checks of every plan, plus the fallback planner for the plans it replaces.

    python bench/bench_safety.py --planner constant-velocity --episodes 4 --json out/bench_safety.json
    OMP_NUM_THREADS=1 python bench/bench_safety.py --planner bcssn --episodes 2 --batch-sizes 1,16
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from model.files import atomic_write
from model.planners.base import Planner, PlanningInput
from model.planners.registry import make_planner
from model.planners.safety import SafetyLayer
from world.loop import run_local_episode
from world.scenarios import suite_schedule
from world.sim import MockWorld


class _Capture:
    """A planner that plans as ``inner`` and keeps every input it was asked for."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.name = inner.name
        self.needs_raster = inner.needs_raster
        self.inputs: list[PlanningInput] = []

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        self.inputs.extend(batch)
        return self.inner.plan(batch)


class _Interventions:
    """Episode hooks that count the plans ``layer`` replaced, one step at a time."""

    def __init__(self, layer: SafetyLayer) -> None:
        self.layer = layer
        self.count = 0

    def start(self, world: MockWorld) -> None: ...

    def after_step(self, world: MockWorld) -> None:
        self.count += sum(decision.intervened for decision in self.layer.last_decisions)

    def finish(self, world: MockWorld) -> None: ...


def visited_inputs(layer: SafetyLayer, episodes: int, seed: int) -> tuple[list[PlanningInput], int]:
    """The inputs of episodes 0 .. episodes - 1 driven by ``layer``, and how many plans it replaced there."""
    capture = _Capture(layer.inner)
    driver = SafetyLayer(capture, layer.config)
    interventions = _Interventions(driver)
    world = MockWorld()
    schedule = suite_schedule("all", episodes, seed)
    for episode_id, (scenario, episode_seed) in enumerate(tqdm(schedule, desc="episodes", unit="ep")):
        run_local_episode(world, driver, scenario, episode_seed, episode_id, interventions)
    return capture.inputs, interventions.count


def time_per_plan_us(planner: Planner, batch: list[PlanningInput]) -> float:
    started = time.perf_counter()
    planner.plan(batch)
    return (time.perf_counter() - started) * 1e6 / len(batch)


def measure(layer: SafetyLayer, inputs: list[PlanningInput], size: int) -> dict[str, float]:
    """p50 and mean microseconds per plan, inner alone and with the layer, over ``inputs`` cut in batches."""
    batches = [inputs[i : i + size] for i in range(0, len(inputs) - size + 1, size)]
    inner_us, layer_us = [], []
    for batch in batches:
        inner_us.append(time_per_plan_us(layer.inner, batch))
        layer_us.append(time_per_plan_us(layer, batch))
    inner, wrapped = np.array(inner_us), np.array(layer_us)
    return {
        "batches": len(batches),
        "inner_p50_us": float(np.median(inner)),
        "layer_p50_us": float(np.median(wrapped)),
        "inner_mean_us": float(inner.mean()),
        "layer_mean_us": float(wrapped.mean()),
        "added_mean_us": float((wrapped - inner).mean()),
        "ratio_mean": float(wrapped.mean() / inner.mean()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner", default="constant-velocity", help="the planner the layer wraps")
    parser.add_argument("--checkpoint", type=Path)
    parser.add_argument("--episodes", type=int, default=4, help="episodes of the suite whose states are timed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch-sizes", default="1,16")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    layer = make_planner(args.planner, args.checkpoint, safety=True)
    assert isinstance(layer, SafetyLayer)
    inputs, replaced = visited_inputs(layer, args.episodes, args.seed)
    print(
        f"{layer.name}: {len(inputs)} states of {args.episodes} episodes; the layer replaced {replaced} plans "
        f"({100.0 * replaced / max(1, len(inputs)):.1f} %) while driving them"
    )
    figures = {}
    for size in (int(s) for s in args.batch_sizes.split(",")):
        row = measure(layer, inputs, size)
        figures[f"batch_{size}"] = row
        print(
            f"batch {size:2d} ({row['batches']} batches): {args.planner} {row['inner_mean_us']:8.1f} us/plan, "
            f"with the layer {row['layer_mean_us']:8.1f} us/plan (p50 {row['inner_p50_us']:.1f} -> "
            f"{row['layer_p50_us']:.1f}); the layer adds {row['added_mean_us']:.1f} us/plan, "
            f"x{row['ratio_mean']:.2f}"
        )
    if args.json:
        record = {"planner": layer.name, "episodes": args.episodes, "states": len(inputs), "replaced": replaced}
        atomic_write(args.json, (json.dumps({**record, **figures}, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
