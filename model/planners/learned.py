"""A trained network as a Planner: a batch of rasters (or, for the vectorized network, of scenes) in, one
forward pass, (B, 12, 3) trajectories out."""

from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from model.files import checkpoint_config_path
from model.planners.base import NO_HISTORY, TRAJECTORY_STEPS, HistoryRequest, PlanningInput
from model.planners.onnx import Forward, input_shape, onnx_forward, stacked_rasters
from model.planners.runtime import DEFAULT_RUNTIME, PlannerRuntime, check_device_name

if TYPE_CHECKING:  # torch is imported when a planner is built, so importing this module stays cheap
    from torch import nn

    from model.networks.checkpoint import CheckpointInfo
    from model.planners.vectorized import SceneForward

TRAIN_COMMAND = "bcssn-sim train --model bcssn --data TRAIN.zarr --val VAL.zarr --out DIR"
Backend = Literal["torch", "onnxruntime"]


def default_checkpoint_path() -> Path:
    """The shipped BCSSN checkpoint (its config is the .json beside it)."""
    return Path(__file__).resolve().parent.parent / "weights" / "bcssn_default.safetensors"


class NetworkPlanner:
    """Plans with a checkpoint written by ``bcssn-sim train`` (safetensors + JSON config).

    ``name`` is the checkpoint's network name (e.g. "bcssn", "resnet50"); ``raster_config`` the geometry and
    style of the rasters it was trained on, from the checkpoint's JSON (``planning_input`` renders them so).
    The network is put in its inference form (BN folded, RepVGG fused) once, at load. ``runtime`` says how it
    runs: on ``runtime.device`` "cpu" the default backend is "onnxruntime" (it exports the network at load, a few
    seconds, cached in ``runtime.cache_dir``, and runs BCSSN 2.0x faster than torch channels-last at batch 1 to 4
    and 1.35x at batch 16 on one thread, bench/bench_eval.py; a batch runs in chunks of ``runtime.micro_batch``);
    ``backend="torch"`` runs torch on the device (cpu, cuda, cuda:N or mps; torch is the default backend off the
    CPU, whole batches). A device this torch cannot run on is refused at load, with the reason.
    """

    needs_raster = True

    def __init__(
        self,
        checkpoint: Path | str | None = None,
        backend: Backend | None = None,
        runtime: PlannerRuntime = DEFAULT_RUNTIME,
    ) -> None:
        from model.networks import load_checkpoint, prepare_for_inference

        device = available_device(runtime.device)
        backend = backend or ("onnxruntime" if device == "cpu" else "torch")
        path = Path(checkpoint) if checkpoint is not None else default_checkpoint_path()
        if not path.is_file() or not checkpoint_config_path(path).is_file():
            raise FileNotFoundError(
                f"no checkpoint at {path} (+ {checkpoint_config_path(path).name}); train one with `{TRAIN_COMMAND}` "
                f"and copy DIR/best.safetensors and DIR/best.json there, or pass a checkpoint path"
            )
        if backend == "onnxruntime" and device != "cpu":
            raise ValueError("backend 'onnxruntime' runs on the CPU only; use backend 'torch' for other devices")
        model, info = load_checkpoint(path, device)
        model = prepare_for_inference(model)
        # A network without a raster (the vectorized planner) plans from the scene and map themselves.
        self.needs_raster = bool(getattr(model, "needs_raster", True))
        if self.needs_raster:
            self.raster_config = info.raster_config()
            self._plan = _raster_plan(model, info, path, backend, runtime)
        else:
            self.history = _scene_history(info)
            self._plan = _scene_plan(model, info, path, backend, runtime, observed=self.history.num_frames > 0)
        self.name = info.network
        self.checkpoint = path
        self.backend = backend

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        """(B, 12, 3) float64 x_m, y_m, yaw_rad at t = 0.1 .. 1.2 s in each ego frame."""
        if not batch:
            return np.zeros((0, TRAJECTORY_STEPS, 3))
        return np.asarray(self._plan(batch), dtype=np.float64)


def available_device(device: str) -> str:
    """``device`` (see ``PlannerRuntime.device``) if this torch can run on it; else a ValueError that says why."""
    import torch

    name = check_device_name(device)
    if name.startswith("cuda"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = int(name.partition(":")[2] or 0)
        if index >= count:
            raise ValueError(
                f"planner device {name!r}: torch {torch.__version__} sees {count} CUDA device(s) "
                "(a CPU build of torch, no driver, or CUDA_VISIBLE_DEVICES)"
            )
    if name == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"planner device 'mps': torch {torch.__version__} sees no Apple GPU")
    return name


def _set_torch_threads(runtime: PlannerRuntime) -> None:
    import torch

    if runtime.threads is not None:
        torch.set_num_threads(runtime.threads)


def _raster_plan(
    model: "nn.Module", info: "CheckpointInfo", checkpoint: Path, backend: Backend, runtime: PlannerRuntime
) -> "SceneForward":
    config = info.raster_config()
    if backend == "onnxruntime":
        path = _cached_export(model, info, checkpoint, runtime)
        forward = onnx_forward(path, runtime.threads, runtime.micro_batch, runtime.spinning, input_shape(config))
    else:
        forward = _torch_forward(model, runtime)
    return lambda batch: forward(stacked_rasters(batch, NetworkPlanner.__name__, config))


def _scene_history(info: "CheckpointInfo") -> HistoryRequest:
    """The past a vectorized checkpoint reads: one frame per history point if it was trained on observed agent
    histories, none if on constant-velocity ones."""
    from model.data.vectorize import POINTS_PER_POLYLINE
    from model.networks.vectorized import agent_history_of

    observed = agent_history_of(info.metadata.get("input", {}), info.origin) == "observed"
    return HistoryRequest(POINTS_PER_POLYLINE - 1, 1) if observed else NO_HISTORY


def _scene_plan(
    model: "nn.Module",
    info: "CheckpointInfo",
    checkpoint: Path,
    backend: Backend,
    runtime: PlannerRuntime,
    observed: bool,
) -> "SceneForward":
    from model.networks.vectorized import check_vector_input
    from model.planners.vectorized import onnx_scene_forward, torch_scene_forward

    check_vector_input(info.metadata.get("input", {}), info.origin)
    if backend == "onnxruntime":
        path = _cached_export(model, info, checkpoint, runtime)
        return onnx_scene_forward(path, runtime.threads, runtime.spinning, observed)
    _set_torch_threads(runtime)
    return torch_scene_forward(model, observed)


def _cached_export(model: "nn.Module", info: "CheckpointInfo", checkpoint: Path, runtime: PlannerRuntime) -> Path:
    from model.networks.onnx_export import cached_onnx_export

    return cached_onnx_export(model, info, checkpoint, runtime.cache_dir)


def _torch_forward(model: "nn.Module", runtime: PlannerRuntime) -> Forward:
    import torch

    _set_torch_threads(runtime)

    # Channels-last weights: measurably faster convs on CPU (bench/bench_models.py), and the NHWC
    # rasters become channels-last NCHW tensors by a permute, without a copy.
    # torch's stubs for Module.to lack its memory_format keyword, which it takes at run time (documented)
    model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    device = next(model.parameters()).device

    def forward(rasters: np.ndarray) -> np.ndarray:
        images = torch.from_numpy(rasters).to(device).permute(0, 3, 1, 2)
        with torch.inference_mode():
            return model(images).cpu().numpy()

    return forward
