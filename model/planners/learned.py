"""A trained network as a Planner: a batch of rasters (or, for the vectorized network, of scenes) in, one
forward pass, (B, 12, 3) trajectories out."""

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from model.files import checkpoint_config_path
from model.planners.base import (
    TRAJECTORY_STEPS,
    PlanningInput,
    check_device_name,
    planner_device,
    planner_micro_batch,
    planner_threads,
)
from unity_protocol.messages import RASTER_SHAPE

if TYPE_CHECKING:  # torch is imported when a planner is built, so importing this module stays cheap
    from torch import nn

    from model.planners.vectorized import SceneForward

TRAIN_COMMAND = "bcssn-sim train --model bcssn --data TRAIN.zarr --val VAL.zarr --out DIR"
Backend = Literal["torch", "onnxruntime"]
Forward = Callable[[np.ndarray], np.ndarray]  # (B, H, W, C) float32 rasters -> (B, 12, 3)


def default_checkpoint_path() -> Path:
    """The shipped BCSSN checkpoint (its config is the .json beside it)."""
    return Path(__file__).resolve().parent.parent / "weights" / "bcssn_default.safetensors"


class NetworkPlanner:
    """Plans with a checkpoint written by ``bcssn-sim train`` (safetensors + JSON config).

    ``name`` is the checkpoint's network name (e.g. "bcssn", "resnet50"). The network is put in its
    inference form (BN folded, RepVGG fused) once, at load. ``backend``: "onnxruntime" (the default on the
    CPU: it exports the network at load, a few seconds, and runs BCSSN 2.0x faster than torch channels-last
    at batch 1 to 4 and 1.35x at batch 16 on one thread, bench/bench_eval.py; a batch runs in chunks of
    ``planner_micro_batch()``), or "torch" on ``device`` (cpu, cuda, cuda:N or mps; default
    ``planner_device()``, i.e. ``BCSSN_PLANNER_DEVICE`` or cpu; torch is the default backend off the CPU, whole
    batches). A device this torch cannot run on is refused at load, with the reason.
    """

    needs_raster = True

    def __init__(
        self, checkpoint: Path | str | None = None, device: str | None = None, backend: Backend | None = None
    ) -> None:
        from model.networks import load_checkpoint, prepare_for_inference

        device = available_device(device or planner_device())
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
        self._plan = (
            _raster_plan(model, info.network, path, backend)
            if self.needs_raster
            else _scene_plan(model, info.network, path, backend)
        )
        self.name = info.network
        self.checkpoint = path
        self.backend = backend

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        """(B, 12, 3) float64 x_m, y_m, yaw_rad at t = 0.1 .. 1.2 s in each ego frame."""
        if not batch:
            return np.zeros((0, TRAJECTORY_STEPS, 3))
        return np.asarray(self._plan(batch), dtype=np.float64)


def available_device(device: str) -> str:
    """``device`` (see ``planner_device``) if this torch can run on it; else a ValueError that says why."""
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


def _set_torch_threads() -> None:
    import torch

    if (threads := planner_threads()) is not None:
        torch.set_num_threads(threads)


def _raster_plan(model: "nn.Module", name: str, checkpoint: Path, backend: Backend) -> "SceneForward":
    forward = _onnxruntime_forward(model, name, checkpoint) if backend == "onnxruntime" else _torch_forward(model)
    return lambda batch: forward(stacked_rasters(batch, NetworkPlanner.__name__))


def _scene_plan(model: "nn.Module", name: str, checkpoint: Path, backend: Backend) -> "SceneForward":
    from model.planners.vectorized import onnx_scene_forward, torch_scene_forward

    if backend == "onnxruntime":
        return onnx_scene_forward(cached_onnx_export(model, name, checkpoint), threads=planner_threads())
    _set_torch_threads()
    return torch_scene_forward(model)


def _torch_forward(model: "nn.Module") -> Forward:
    import torch

    _set_torch_threads()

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


def onnx_cache_path(checkpoint: Path) -> Path:
    """Where the ONNX export of ``checkpoint`` is kept: ``$BCSSN_CACHE_DIR`` (default ~/.cache/bcssn-sim)
    /onnx/<sha256 of the weights, the config and the torch version>.onnx. Exporting takes seconds to a
    minute; every later load of the same checkpoint reads the file."""
    import hashlib

    import torch

    digest = hashlib.sha256(torch.__version__.encode())
    for part in (checkpoint, checkpoint_config_path(checkpoint)):
        digest.update(part.read_bytes())
    root = Path(os.environ.get("BCSSN_CACHE_DIR", Path.home() / ".cache" / "bcssn-sim"))
    return root / "onnx" / f"{digest.hexdigest()[:32]}.onnx"


def cached_onnx_export(model: "nn.Module", name: str, checkpoint: Path) -> Path:
    """``onnx_cache_path(checkpoint)``, exported from ``model`` first if it is not there yet."""
    from model.training.export import export_onnx

    path = onnx_cache_path(checkpoint)
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent) as directory:  # renamed whole: no reader sees half a file
            os.replace(export_onnx(model, Path(directory) / f"{name}.onnx", {"network": name}), path)
    return path


def _onnxruntime_forward(model: "nn.Module", name: str, checkpoint: Path) -> Forward:
    from model.planners.onnx import onnx_forward

    return onnx_forward(
        cached_onnx_export(model, name, checkpoint), threads=planner_threads(), micro_batch=planner_micro_batch()
    )


def stacked_rasters(batch: list[PlanningInput], planner: str) -> np.ndarray:
    """(B, 224, 224, 5) float32: the batch's rasters, each checked for presence and shape."""
    for index, item in enumerate(batch):
        if item.raster is None:
            raise ValueError(f"batch[{index}]: {planner} needs a raster, got None")
        if item.raster.shape != RASTER_SHAPE:
            raise ValueError(f"batch[{index}]: raster shape {item.raster.shape}, expected {RASTER_SHAPE}")
    return np.stack([np.asarray(item.raster, dtype=np.float32) for item in batch])
