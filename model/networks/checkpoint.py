"""Network checkpoints: weights as safetensors + a JSON config beside them (``X.safetensors`` / ``X.json``),
and ``create_model``, the one entry point that builds a registered network by name and loads its weights.
Files are written atomically (temp, fsync, rename), so a crash at any point leaves the previous good file
in place. (A training run's resume state is model.training.checkpoint.)
"""

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors
from torch import nn

from model.files import atomic_write, checkpoint_config_path
from model.networks.registry import NetworkConfig, create_network
from model.raster import DEFAULT_CONFIG, RasterConfig, raster_config_from_spec, raster_spec
from unity_protocol.messages import TRAJECTORY_DT_S, TRAJECTORY_STEPS

CHECKPOINT_FORMAT = "bcssn-sim-checkpoint/1"


def raster_input_spec(config: RasterConfig) -> dict[str, Any]:
    """What a raster network consumes, the raster's geometry and style included (a network trained at 0.5 m/px
    is wrong at any other scale, one trained on l5kit's drawing reads the default style worse); stored in the
    checkpoint so a consumer (planners, server, Unity, export) needs no code."""
    return {
        "layout": "NCHW float32",
        **raster_spec(config),
        "range": [0.0, 1.0],
        "normalisation": "none: l5kit py_semantic raster values are fed as they are",
    }


OUTPUT_SPEC: dict[str, Any] = {
    "shape": [TRAJECTORY_STEPS, 3],
    "fields": ["x_m", "y_m", "yaw_rad"],
    "frame": "ego at t=0 (x forward, y left, yaw counter-clockwise)",
    "times_s": [round(TRAJECTORY_DT_S * (i + 1), 3) for i in range(TRAJECTORY_STEPS)],
}


@dataclass(frozen=True)
class CheckpointInfo:
    """The JSON beside the weights."""

    network: str
    network_config: dict[str, Any]
    metadata: dict[str, Any]  # input and output descriptions, training args, metrics, ...
    origin: str = "checkpoint"  # where it was read from, for messages

    def raster_config(self) -> RasterConfig:
        """The geometry and style of the rasters the network was trained on (its JSON's ``input``); a checkpoint
        written before styles were recorded reads as the default style, with a warning."""
        return raster_config_from_spec(self.metadata.get("input", {}), self.origin)


def unwrap(model: nn.Module) -> nn.Module:
    """The plain network inside a DistributedDataParallel wrapper (or the model itself)."""
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def save_checkpoint(
    path: Path,
    model: nn.Module,
    network: str,
    metadata: Mapping[str, Any],
    raster_config: RasterConfig = DEFAULT_CONFIG,
    input_extra: Mapping[str, Any] | None = None,
) -> None:
    """Weights to ``path`` (.safetensors), then name + config + input and output descriptions + ``metadata`` to
    ``path``.json. The input is the network's own ``input_spec`` (the vectorized network's polylines), else the
    rasters of ``raster_config`` it was trained on, with ``input_extra`` (what the run chose of the input, e.g.
    the vectorized network's ``agent_history``).

    The JSON is written second: a JSON present means its weights are complete.
    """
    net = unwrap(model)
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    atomic_write(path, save_safetensors(state, metadata={"format": CHECKPOINT_FORMAT, "network": network}))
    document = {
        "format": CHECKPOINT_FORMAT,
        "network": network,
        "network_config": cast(NetworkConfig, net.config).model_dump(mode="json"),
        "input": {**(getattr(net, "input_spec", None) or raster_input_spec(raster_config)), **(input_extra or {})},
        "output": OUTPUT_SPEC,
        "torch_version": torch.__version__,
        **metadata,
    }
    atomic_write(checkpoint_config_path(path), json.dumps(document, indent=2).encode())


def read_checkpoint_info(path: Path) -> CheckpointInfo:
    """The JSON beside the weights at ``path``; FileNotFoundError names both files when either is missing."""
    if not path.is_file() or not checkpoint_config_path(path).is_file():
        raise FileNotFoundError(f"checkpoint {path} (and its {checkpoint_config_path(path).name}) not found")
    document = json.loads(checkpoint_config_path(path).read_text())
    if document.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{checkpoint_config_path(path)}: not a {CHECKPOINT_FORMAT} checkpoint config")
    reserved = {"format", "network", "network_config"}
    return CheckpointInfo(
        network=document["network"],
        network_config=document["network_config"],
        metadata={k: v for k, v in document.items() if k not in reserved},
        origin=str(checkpoint_config_path(path)),
    )


def create_model(name: str, checkpoint: Path | str | None = None, **overrides: Any) -> nn.Module:
    """Network ``name`` (see ``list_networks()``), in training mode, on the CPU.

    Without ``checkpoint``: its default config with ``overrides`` applied, freshly initialised. With one:
    the config saved beside those weights (``overrides`` on top), and the weights loaded strictly, so a
    checkpoint of another network, or an override that changes the architecture, is an error.
    """
    if checkpoint is None:
        return create_network(name, **overrides)
    path = Path(checkpoint)
    info = read_checkpoint_info(path)
    if info.network != name:
        raise ValueError(f"{path} holds a {info.network!r} network, not {name!r}")
    model = create_network(name, **{**info.network_config, **overrides})
    model.load_state_dict(load_safetensors(path.read_bytes()))
    return model


def load_checkpoint(path: Path | str, device: str | torch.device = "cpu") -> tuple[nn.Module, CheckpointInfo]:
    """The network a checkpoint holds, whatever its name, with its weights: eval mode, on ``device``."""
    info = read_checkpoint_info(Path(path))
    return create_model(info.network, checkpoint=path).to(device).eval(), info
