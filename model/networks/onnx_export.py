"""ONNX export of a trained network (Unity's inference engine and ONNX Runtime take ONNX).

The exported graph is the inference form (BN folded, RepVGG re-parameterised) with a dynamic batch:
input ``raster`` (B, 5, 224, 224) float32, output ``trajectory`` (B, 12, 3) x_m, y_m, yaw_rad. A network
without a raster (the vectorized planner) names its own inputs through ``example_inputs``.
"""

import json
import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime
import torch
from torch import nn

from model.networks import prepare_for_inference

INPUT_NAME = "raster"
OUTPUT_NAME = "trajectory"
# Logs one warning per torchvision operator it cannot register: torchvision cannot be installed beside this torch,
# and no network here uses its operators, so those lines only alarm whoever runs `eval` or `export`.
TORCHVISION_REGISTRATION_LOGGER = "torch.onnx._internal.exporter._registration"


def export_onnx(model: nn.Module, path: Path, metadata: dict[str, Any], image_size: int = 224) -> Path:
    """Write ``model`` (made inference-ready, in place) to ``path``; ``metadata`` goes into the
    ONNX metadata_props as JSON values so the file describes itself."""
    model = prepare_for_inference(model).cpu()
    example = example_inputs(model, 2, torch.Generator().manual_seed(0), image_size)
    batch_dim = torch.export.Dim("batch")  # one symbol: every input shares the batch
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings(), _quiet(TORCHVISION_REGISTRATION_LOGGER):
        warnings.simplefilter("ignore")  # the exporter's deprecation chatter is not actionable here
        torch.onnx.export(
            model,
            tuple(example.values()),
            str(path),
            input_names=list(example),
            output_names=[OUTPUT_NAME],
            dynamic_shapes={name: {0: batch_dim} for name in example},
            dynamo=True,
            verbose=False,
        )
    document = onnx.load(str(path))
    onnx.helper.set_model_props(document, {key: json.dumps(value) for key, value in metadata.items()})
    onnx.save(document, str(path))
    return path


@contextmanager
def _quiet(logger_name: str) -> Iterator[None]:
    """Only errors from ``logger_name`` while the block runs; its level as it was afterwards."""
    logger = logging.getLogger(logger_name)
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def example_inputs(
    model: nn.Module, batch: int, generator: torch.Generator, image_size: int = 224
) -> dict[str, torch.Tensor]:
    """Seeded random inputs by ONNX input name: the network's own, else a raster batch in [0, 1]."""
    own = getattr(model, "example_inputs", None)
    if callable(own):
        return own(batch, generator)
    config: Any = model.config  # the raster network's own pydantic config (nn.Module's typing sees Tensor | Module)
    return {INPUT_NAME: torch.rand(batch, config.in_channels, image_size, image_size, generator=generator)}


def onnx_max_abs_error(model: nn.Module, path: Path, batch: int = 3, seed: int = 0, image_size: int = 224) -> float:
    """Largest |torch - onnxruntime| over a seeded random input batch (model in eval mode)."""
    inputs = example_inputs(model, batch, torch.Generator().manual_seed(seed), image_size)
    with torch.inference_mode():
        expected = model.eval()(*inputs.values()).numpy()
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (actual,) = session.run([OUTPUT_NAME], {name: value.numpy() for name, value in inputs.items()})
    return float(np.abs(actual - expected).max())
