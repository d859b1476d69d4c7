"""A trained network as a Planner: raster batch in, one forward pass, (B, 12, 3) trajectories out."""

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from model.planners.base import TRAJECTORY_STEPS, PlanningInput
from model.raster import DEFAULT_CONFIG, NUM_CHANNELS

if TYPE_CHECKING:  # torch is imported when a planner is built, so importing this module stays cheap
    from torch import nn

RASTER_SHAPE = (DEFAULT_CONFIG.size_px, DEFAULT_CONFIG.size_px, NUM_CHANNELS)  # H, W, C as model.raster renders it
TRAIN_COMMAND = "bcssn-sim train --model bcssn --data TRAIN.zarr --val VAL.zarr --out DIR"
Backend = Literal["torch", "onnxruntime"]
Forward = Callable[[np.ndarray], np.ndarray]  # (B, H, W, C) float32 rasters -> (B, 12, 3)


def default_checkpoint_path() -> Path:
    """The shipped BCSSN checkpoint (its config is the .json beside it)."""
    return Path(__file__).resolve().parent.parent / "weights" / "bcssn_default.safetensors"


class NetworkPlanner:
    """Plans with a checkpoint written by ``bcssn-sim train`` (safetensors + JSON config).

    ``name`` is the checkpoint's network name (e.g. "bcssn", "resnet50"). The network is put in its
    inference form (BN folded, RepVGG fused) once, at load. ``backend``: "torch" on ``device`` (a
    torch device string), or "onnxruntime" (CPU only; exports the network at load, a few seconds,
    and halves BCSSN's batch-1 CPU latency: see bench/bench_models.py).
    """

    needs_raster = True

    def __init__(self, checkpoint: Path | str | None = None, device: str = "cpu", backend: Backend = "torch") -> None:
        from model.networks import prepare_for_inference
        from model.training.checkpoint import config_path, load_checkpoint

        path = Path(checkpoint) if checkpoint is not None else default_checkpoint_path()
        if not path.is_file() or not config_path(path).is_file():
            raise FileNotFoundError(
                f"no checkpoint at {path} (+ {config_path(path).name}); train one with `{TRAIN_COMMAND}` "
                f"and copy DIR/best.safetensors and DIR/best.json there, or pass a checkpoint path"
            )
        if backend == "onnxruntime" and device != "cpu":
            raise ValueError("backend 'onnxruntime' runs on the CPU only; use backend 'torch' for other devices")
        model, info = load_checkpoint(path, device)
        model = prepare_for_inference(model)
        # A network without a raster (the vectorized planner) plans from the scene and map themselves.
        self.needs_raster = bool(getattr(model, "needs_raster", True))
        if not self.needs_raster and backend != "torch":
            raise ValueError(f"{info.network} runs on backend 'torch' only; its ONNX export is `bcssn-sim export`")
        self._model = model
        self._forward = _onnxruntime_forward(model, info.network) if backend == "onnxruntime" else _torch_forward(model)
        self.name = info.network
        self.checkpoint = path
        self.backend = backend

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        """(B, 12, 3) float64 x_m, y_m, yaw_rad at t = 0.1 .. 1.2 s in each ego frame."""
        if not batch:
            return np.zeros((0, TRAJECTORY_STEPS, 3))
        if not self.needs_raster:
            from model.networks.vectorized import plan_scenes

            return plan_scenes(self._model, [i.scene for i in batch], [i.road_map for i in batch]).astype(np.float64)
        rasters = np.stack([_checked_raster(item, index) for index, item in enumerate(batch)])
        return np.asarray(self._forward(rasters), dtype=np.float64)


def _torch_forward(model: "nn.Module") -> Forward:
    import torch

    # Channels-last weights: measurably faster convs on CPU (bench/bench_models.py), and the NHWC
    # rasters become channels-last NCHW tensors by a permute, without a copy.
    model = model.to(memory_format=torch.channels_last)
    device = next(model.parameters()).device

    def forward(rasters: np.ndarray) -> np.ndarray:
        images = torch.from_numpy(rasters).to(device).permute(0, 3, 1, 2)
        with torch.inference_mode():
            return model(images).cpu().numpy()

    return forward


def _onnxruntime_forward(model: "nn.Module", name: str) -> Forward:
    import onnxruntime

    from model.training.export import INPUT_NAME, OUTPUT_NAME, export_onnx

    with tempfile.TemporaryDirectory() as directory:
        path = export_onnx(model, Path(directory) / f"{name}.onnx", {"network": name})
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])

    def forward(rasters: np.ndarray) -> np.ndarray:
        images = np.ascontiguousarray(rasters.transpose(0, 3, 1, 2))  # NHWC -> NCHW
        return session.run([OUTPUT_NAME], {INPUT_NAME: images})[0]

    return forward


def _checked_raster(item: PlanningInput, index: int) -> np.ndarray:
    if item.raster is None:
        raise ValueError(f"batch[{index}]: NetworkPlanner needs a raster, got None")
    if item.raster.shape != RASTER_SHAPE:
        raise ValueError(f"batch[{index}]: raster shape {item.raster.shape}, expected {RASTER_SHAPE}")
    return np.asarray(item.raster, dtype=np.float32)
