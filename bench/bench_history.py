"""The cost of history in plan latency: a network that reads k past frames against the same network without.

On the real l5kit sample (its frames in order, each world's past from a ``server.history.HistoryBuffer`` as the
server keeps it), per frame: ``planning_input`` (the raster, with its past frames for the history network) and
the planner's ``plan`` of a batch of one, as ``server.pipeline`` does them. ``--network bcssn`` (the default):
BCSSN at its default size at history k against history 0; ``--network vectorized``: the vectorized network on
observed agent histories (9 past frames) against constant-velocity ones. Networks are freshly initialised
(latency does not depend on the weights), behind ``NetworkPlanner`` with the CPU default backend (ONNX Runtime;
``--backend torch`` for torch). The two are timed in alternation, frame by frame, so that a loaded machine
slows both alike; the result is the ratio of the medians.

    python bench/bench_history.py [--network bcssn] [--history-frames 10] [--history-step 1] [--repeats 3]
        [--json PATH]
"""

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Literal

import torch

from model.data.l5kit_zarr import L5kitZarr
from model.networks import create_network
from model.networks.checkpoint import save_checkpoint
from model.networks.registry import raster_input_overrides
from model.planners.base import planner_history, planning_input
from model.planners.learned import NetworkPlanner
from model.planners.runtime import PlannerRuntime
from model.raster import DEFAULT_CONFIG, RasterConfig
from server.history import HistoryBuffer

DEFAULT_SAMPLE = Path(__file__).resolve().parents[1].parent / "shared/data/l5kit_sample/single_scene.zarr"


Backend = Literal["torch", "onnxruntime"]


def _loaded(path: Path, backend: Backend, directory: Path) -> NetworkPlanner:
    return NetworkPlanner(path, backend=backend, runtime=PlannerRuntime(threads=1, cache_dir=directory))


def raster_planner(config: RasterConfig, directory: Path, backend: Backend) -> NetworkPlanner:
    """A BCSSN reading rasters of ``config`` (random weights), loaded as the server loads a checkpoint."""
    path = directory / f"bcssn_history{config.history_num_frames}.safetensors"
    network = create_network("bcssn", **raster_input_overrides("bcssn", config))
    save_checkpoint(path, network, "bcssn", {}, config)
    return _loaded(path, backend, directory)


def vector_planner(agent_history: str, directory: Path, backend: Backend) -> NetworkPlanner:
    """The vectorized network (random weights, one set for both) on ``agent_history`` agent histories."""
    path = directory / f"vectorized_{agent_history}.safetensors"
    torch.manual_seed(0)
    network = create_network("vectorized")
    save_checkpoint(path, network, "vectorized", {}, input_extra={"agent_history": agent_history})
    return _loaded(path, backend, directory)


def timed_plans_ms(data: L5kitZarr, planners: dict[str, NetworkPlanner]) -> dict[str, list[float]]:
    """Per planner, the ms of planning_input + plan for each frame of the data, the planners in turn."""
    buffers = {name: HistoryBuffer() for name in planners}
    times: dict[str, list[float]] = {name: [] for name in planners}
    for frame in range(data.num_frames):
        scene = data.scene_frame(frame)
        road_map = data.road_map(int(data.frame_scene[frame]))
        for name, planner in planners.items():
            wanted = planner_history(planner)
            start = time.perf_counter()
            history = buffers[name].observe(scene, wanted.num_frames, wanted.step_size) if wanted.num_frames else ()
            planner.plan([planning_input(planner, scene, road_map, history=history)])
            times[name].append((time.perf_counter() - start) * 1e3)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_SAMPLE, help="an l5kit zarr (default: the real sample)")
    parser.add_argument("--network", choices=("bcssn", "vectorized"), default="bcssn")
    parser.add_argument("--history-frames", type=int, default=10, help="bcssn: past frames drawn")
    parser.add_argument("--history-step", type=int, default=1)
    parser.add_argument("--backend", choices=("onnxruntime", "torch"), default="onnxruntime")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the data (the first warms up)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    data = L5kitZarr(args.data)
    history = dataclasses.replace(
        DEFAULT_CONFIG, history_num_frames=args.history_frames, history_step_size=args.history_step
    )
    with tempfile.TemporaryDirectory() as directory:
        planners = (
            {
                "history_0": raster_planner(DEFAULT_CONFIG, Path(directory), args.backend),
                f"history_{args.history_frames}": raster_planner(history, Path(directory), args.backend),
            }
            if args.network == "bcssn"
            else {
                name: vector_planner(name, Path(directory), args.backend) for name in ("constant-velocity", "observed")
            }
        )
        runs = [timed_plans_ms(data, planners) for _ in range(args.repeats)]
    kept = {name: [ms for run in runs[1:] or runs for ms in run[name]] for name in planners}
    medians = {name: statistics.median(values) for name, values in kept.items()}
    without, with_history = medians.values()
    result = {
        "data": str(args.data),
        "network": args.network,
        "backend": args.backend,
        **(
            {"history_frames": args.history_frames, "history_step": args.history_step}
            if args.network == "bcssn"
            else {}
        ),
        "plans_timed_per_planner": len(next(iter(kept.values()))),
        "median_plan_ms": medians,
        "ratio_with_history_to_without": with_history / without,
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
