"""ONNX export of a trained network (Unity's inference engine and ONNX Runtime take ONNX), and the cache of
the exports the network planners run on.

The exported graph is the inference form (BN folded, RepVGG re-parameterised) with a dynamic batch:
input ``raster`` (B, 5, 224, 224) float32, output ``trajectory`` (B, 12, 3) x_m, y_m, yaw_rad. A network
without a raster (the vectorized planner) names its own inputs through ``example_inputs``. The file's
metadata (``checkpoint_metadata``) carries the checkpoint's input description, so a reader knows the raster
geometry and style the network was trained on.
"""

import hashlib
import json
import logging
import os
import tempfile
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

from model.files import checkpoint_config_path
from model.networks.checkpoint import CheckpointInfo
from model.networks.inference import prepare_for_inference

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


def checkpoint_metadata(info: CheckpointInfo) -> dict[str, Any]:
    """What an export of a checkpoint records about it: the network, its config, and its input (raster
    geometry and style, or the polylines) and output descriptions from the checkpoint's JSON."""
    metadata: dict[str, Any] = {"network": info.network, "network_config": info.network_config}
    metadata.update({key: info.metadata[key] for key in ("input", "output") if key in info.metadata})
    return metadata


def onnx_cache_path(checkpoint: Path, cache_dir: Path) -> Path:
    """Where the ONNX export of ``checkpoint`` is kept: ``cache_dir``/onnx/<sha256 of the weights, the config
    and the torch version>.onnx. Exporting takes seconds to a minute; every later load of the same checkpoint
    reads the file."""
    digest = hashlib.sha256(torch.__version__.encode())
    for part in (checkpoint, checkpoint_config_path(checkpoint)):
        digest.update(part.read_bytes())
    return cache_dir / "onnx" / f"{digest.hexdigest()[:32]}.onnx"


def cached_onnx_export(model: nn.Module, info: CheckpointInfo, checkpoint: Path, cache_dir: Path) -> Path:
    """``onnx_cache_path(checkpoint, cache_dir)``, exported from ``model`` (the network ``checkpoint`` holds,
    described by ``info``) first if it is not there yet."""
    path = onnx_cache_path(checkpoint, cache_dir)
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent) as directory:  # renamed whole: no reader sees half a file
            exported = export_onnx(model, Path(directory) / f"{info.network}.onnx", checkpoint_metadata(info))
            os.replace(exported, path)
    return path
