"""A training run's resume state (model, optimizer, scheduler, counters, RNG), written atomically.

The network checkpoints a run produces (safetensors + JSON) are model.networks.checkpoint's.
"""

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from model.files import atomic_write


def save_state(path: Path, state: Mapping[str, Any]) -> None:
    """Resume state as one atomic torch file."""
    buffer = io.BytesIO()
    torch.save(dict(state), buffer)
    atomic_write(path, buffer.getvalue())


def load_state(path: Path) -> dict[str, Any]:
    # weights_only: the state holds only tensors, numbers and containers, never pickled code.
    return torch.load(path, map_location="cpu", weights_only=True)
