"""Any ONNX raster planner with l5kit's signature, on ONNX Runtime, batched like our networks.

The signature (checked when the model is loaded; every difference is named in one error):

- one input, float32, shape (N, 5, 224, 224): N the batch (a symbolic dimension, or a fixed number:
  then batches are run in chunks of N, the last one zero-padded), 5 channels [agents, ego, map R, G, B]
  of l5kit's ``py_semantic`` raster with history 0 (how model.raster renders it, NCHW here);
- one output, float32, shape (N, 36) or (N, 12, 3): for each of the 12 waypoints at 0.1 .. 1.2 s, x_m,
  y_m, yaw_rad in the ego frame, in that order (l5kit's RasterizedPlanningModel reshapes its 36 outputs
  to (12, 3) the same way).

``bcssn-sim export`` writes one such model, with the checkpoint's input description in its metadata
(``input``: the raster geometry and style it was trained on); the planner renders its rasters so. A model
without that metadata (another tool's, or an export from before styles were recorded) is read in the default
style, with a warning: for a model trained on l5kit's own rasters, whose map background is white where ours is
black (model.raster), that is the wrong one.
"""

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from model.planners.base import TRAJECTORY_STEPS, PlanningInput
from model.planners.runtime import DEFAULT_RUNTIME, PlannerRuntime
from model.raster import RasterConfig, raster_config_from_spec
from unity_protocol.messages import RASTER_SHAPE

if TYPE_CHECKING:
    import onnxruntime

Forward = Callable[[np.ndarray], np.ndarray]  # (B, H, W, C) float32 rasters -> (B, 12, 3)

INPUT_SHAPE = (RASTER_SHAPE[2], RASTER_SHAPE[0], RASTER_SHAPE[1])  # C, H, W after the batch (history 0)
OUTPUT_SHAPES = ((TRAJECTORY_STEPS * 3,), (TRAJECTORY_STEPS, 3))  # after the batch
FLOAT32 = "tensor(float)"


class OnnxSignatureError(ValueError):
    """The model is not an l5kit raster planner: what differs, input by input and output by output."""


@dataclass(frozen=True)
class OnnxSignature:
    input_name: str
    output_name: str
    fixed_batch: int | None  # None: the batch dimension is symbolic (any batch in one run)


def input_shape(config: RasterConfig) -> tuple[int, int, int]:
    """C, H, W of the rasters of ``config`` after the batch (``INPUT_SHAPE`` without history)."""
    return (config.num_channels, config.size_px, config.size_px)


def signature_of(
    session: "onnxruntime.InferenceSession", path: Path, shape: tuple[int, int, int] = INPUT_SHAPE
) -> OnnxSignature:
    """The model's names and batch if its inputs and outputs have the raster planner signature (input ``shape``
    after the batch: C, H, W)."""
    inputs, outputs = session.get_inputs(), session.get_outputs()
    problems = []
    if len(inputs) != 1:
        problems.append(f"{len(inputs)} inputs {[i.name for i in inputs]}, expected 1")
    if len(outputs) != 1:
        problems.append(f"{len(outputs)} outputs {[o.name for o in outputs]}, expected 1")
    if not problems:
        problems += _tensor_problems("input", inputs[0], (shape,))
        problems += _tensor_problems("output", outputs[0], OUTPUT_SHAPES)
        batches = {d for d in (inputs[0].shape[0], outputs[0].shape[0]) if isinstance(d, int)}
        if len(batches) > 1:
            problems.append(f"input batch {inputs[0].shape[0]} but output batch {outputs[0].shape[0]}")
    if problems:
        raise OnnxSignatureError(
            f"{path} is not an l5kit raster planner (float32 N x {' x '.join(map(str, shape))} "
            f"in, N x 36 or N x 12 x 3 out): " + "; ".join(problems)
        )
    batch = inputs[0].shape[0]
    return OnnxSignature(inputs[0].name, outputs[0].name, batch if isinstance(batch, int) else None)


def _tensor_problems(role: str, arg: "onnxruntime.NodeArg", shapes: tuple[tuple[int, ...], ...]) -> list[str]:
    """Dtype and shape differences of one input or output; symbolic dimensions match any size."""
    problems = [] if arg.type == FLOAT32 else [f"{role} {arg.name!r} is {arg.type}, expected {FLOAT32}"]
    shape = list(arg.shape)
    fits = any(
        len(shape) == len(s) + 1 and all(not isinstance(d, int) or d == e for d, e in zip(shape[1:], s, strict=True))
        for s in shapes
    )
    if not fits:
        expected = " or ".join(str(["N", *s]) for s in shapes)
        problems.append(f"{role} {arg.name!r} has shape {shape}, expected {expected}")
    return problems


def cpu_session_options(threads: int | None, spinning: bool = True) -> "onnxruntime.SessionOptions":
    """A planner's ONNX Runtime options on the CPU: ``threads`` intra-op threads (None: ONNX Runtime's default,
    all cores); ``spinning``: whether those threads spin-wait between runs (PlannerRuntime.spinning)."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    if threads is not None:
        options.intra_op_num_threads = threads
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    return options


def onnx_forward(
    path: Path | str,
    threads: int | None = None,
    micro_batch: int | None = None,
    spinning: bool = True,
    shape: tuple[int, int, int] = INPUT_SHAPE,
) -> Forward:
    """A checked ONNX Runtime session on the CPU as a forward function of NHWC raster batches; ``threads``:
    intra-op threads (None: ONNX Runtime's default, all cores); ``micro_batch``: run a batch in chunks of at
    most this many rasters (None: whole); ``spinning``: see ``cpu_session_options``. A model with a fixed batch
    size runs in chunks of that size, the last one zero-padded; ``shape``: C, H, W of its input rasters."""
    return session_forward(cpu_session(path, threads, spinning), Path(path), micro_batch, shape)


def session_forward(
    session: "onnxruntime.InferenceSession",
    path: Path,
    micro_batch: int | None,
    shape: tuple[int, int, int] = INPUT_SHAPE,
) -> Forward:
    """``onnx_forward`` of a session already made (``cpu_session``) of the model at ``path``."""
    signature = signature_of(session, path, shape)
    chunk = signature.fixed_batch or micro_batch

    def run(images: np.ndarray) -> np.ndarray:
        (output,) = session.run([signature.output_name], {signature.input_name: images})
        if output.shape[1:] not in OUTPUT_SHAPES or output.shape[0] != len(images):
            raise ValueError(f"{path.name} returned shape {output.shape} for a batch of {len(images)}")
        return output.reshape(len(images), TRAJECTORY_STEPS, 3)

    def forward(rasters: np.ndarray) -> np.ndarray:
        images = np.ascontiguousarray(rasters.transpose(0, 3, 1, 2), dtype=np.float32)  # NHWC -> NCHW
        if chunk is None or (signature.fixed_batch is None and len(images) <= chunk):
            return run(images)
        parts = [images[start : start + chunk] for start in range(0, len(images), chunk)]
        if signature.fixed_batch is not None:
            parts = [_padded(part, chunk) for part in parts]
        return np.concatenate([run(part) for part in parts])[: len(images)]

    return forward


def cpu_session(path: Path | str, threads: int | None, spinning: bool) -> "onnxruntime.InferenceSession":
    """An ONNX Runtime session of the model at ``path`` on the CPU (``cpu_session_options``); a missing or
    unreadable file is an error that names it."""
    import onnxruntime

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no ONNX model at {path} (`bcssn-sim export --onnx {path.name}` writes ours)")
    try:
        return onnxruntime.InferenceSession(
            str(path), cpu_session_options(threads, spinning), providers=["CPUExecutionProvider"]
        )
    except Exception as exc:  # ORT's own errors are one type per cause; the user needs the file and the cause
        raise ValueError(f"ONNX Runtime cannot load {path}: {exc}") from exc


def onnx_raster_config(session: "onnxruntime.InferenceSession", path: Path) -> RasterConfig:
    """The raster geometry and style the model at ``path`` records in its metadata (``input``, as
    ``bcssn-sim export`` writes it); a model without one is read in the default style, with a warning."""
    text = session.get_modelmeta().custom_metadata_map.get("input")
    try:
        spec = {} if text is None else json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: its metadata 'input' is not JSON: {exc}") from None
    if not isinstance(spec, dict):
        raise ValueError(f"{path}: its metadata 'input' is a {type(spec).__name__}, not an object")
    return raster_config_from_spec(spec, str(path))


def stacked_rasters(batch: list[PlanningInput], planner: str, config: RasterConfig) -> np.ndarray:
    """(B, H, W, C) float32: the batch's rasters, each checked for presence and for ``config``'s shape."""
    shape = (config.size_px, config.size_px, config.num_channels)
    for index, item in enumerate(batch):
        if item.raster is None:
            raise ValueError(f"batch[{index}]: {planner} needs a raster, got None")
        if item.raster.shape != shape:
            raise ValueError(f"batch[{index}]: raster shape {item.raster.shape}, expected {shape}")
    return np.stack([np.asarray(item.raster, dtype=np.float32) for item in batch])


def _padded(images: np.ndarray, size: int) -> np.ndarray:
    missing = size - len(images)
    return images if missing == 0 else np.concatenate([images, np.zeros((missing, *images.shape[1:]), images.dtype)])


class OnnxRasterPlanner:
    """``--planner onnx --checkpoint MODEL.onnx``: plans with any model of the signature above, on rasters of
    the geometry and style its metadata records (``raster_config``)."""

    needs_raster = True

    def __init__(self, path: Path | str, runtime: PlannerRuntime = DEFAULT_RUNTIME) -> None:
        self.path = Path(path)
        session = cpu_session(self.path, runtime.threads, runtime.spinning)
        self.raster_config = onnx_raster_config(session, self.path)
        self._forward = session_forward(session, self.path, runtime.micro_batch, input_shape(self.raster_config))
        self.name = f"onnx:{self.path.stem}"

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        """(B, 12, 3) float64 x_m, y_m, yaw_rad at t = 0.1 .. 1.2 s in each ego frame."""
        if not batch:
            return np.zeros((0, TRAJECTORY_STEPS, 3))
        rasters = stacked_rasters(batch, type(self).__name__, self.raster_config)
        return np.asarray(self._forward(rasters), dtype=np.float64)
