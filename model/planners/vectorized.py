"""The vectorized planner's forward passes: a batch of ``PlanningInput`` (scene + map, no raster) -> plans.

The polylines are built once per batch (``model.networks.vectorized.scene_inputs``, the training data's
code), then run either in torch or on ONNX Runtime (the CPU default, as for the raster networks). The ONNX
graph is the network's own export (``model.networks.onnx_export``): inputs ``features`` (B, N, P, F),
``point_mask`` (B, N, P), ``polyline_mask`` (B, N) float32 with a dynamic batch, output ``trajectory``
(B, 12, 3) x_m, y_m, yaw_rad in the ego frame.
"""

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from model.planners.base import TRAJECTORY_STEPS, PlanningInput

if TYPE_CHECKING:
    from torch import nn

SceneForward = Callable[[list[PlanningInput]], np.ndarray]  # non-empty batch -> (B, 12, 3) float32


def _inputs(batch: list[PlanningInput], observed: bool) -> dict[str, np.ndarray]:
    """The network's named float32 inputs for ``batch`` (each scene in its own ego frame); ``observed``: the
    agents' histories from each item's ``history`` (else constant velocity)."""
    from model.networks.vectorized import INPUT_NAMES, scene_inputs

    histories = [item.history for item in batch] if observed else None
    tensors = scene_inputs([item.scene for item in batch], [item.road_map for item in batch], histories=histories)
    return {name: np.ascontiguousarray(t.numpy()) for name, t in zip(INPUT_NAMES, tensors, strict=True)}


def torch_scene_forward(model: "nn.Module", observed: bool = False) -> SceneForward:
    """``model`` (on its device) in inference mode on a batch of scenes (``observed``: see ``_inputs``)."""
    import torch

    device = next(model.parameters()).device

    def forward(batch: list[PlanningInput]) -> np.ndarray:
        inputs = [torch.from_numpy(value).to(device) for value in _inputs(batch, observed).values()]
        with torch.inference_mode():
            return model(*inputs).cpu().numpy()

    return forward


def onnx_scene_forward(
    path: Path, threads: int | None = None, spinning: bool = True, observed: bool = False
) -> SceneForward:
    """The exported vectorized network at ``path`` on ONNX Runtime's CPU provider; ``threads``: intra-op
    threads (None: ONNX Runtime's default); ``spinning``: whether they spin-wait between runs; ``observed``: see
    ``_inputs``. Its inputs must be the network's three, by name."""
    from model.networks.vectorized import INPUT_NAMES
    from model.planners.onnx import cpu_session

    session = cpu_session(path, threads, spinning)
    names = tuple(arg.name for arg in session.get_inputs())
    if names != INPUT_NAMES:
        raise ValueError(f"{path} has inputs {names}, expected the vectorized network's {INPUT_NAMES}")
    (output,) = session.get_outputs()

    def forward(batch: list[PlanningInput]) -> np.ndarray:
        (plans,) = session.run([output.name], _inputs(batch, observed))
        if plans.shape != (len(batch), TRAJECTORY_STEPS, 3):
            raise ValueError(f"{path.name} returned shape {plans.shape} for a batch of {len(batch)}")
        return plans

    return forward
