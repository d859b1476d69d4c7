"""Files that a crash, or a reader, never sees half of (temp name, fsync, rename), and files named by their
content. Nothing heavier than the standard library: the eval client and `--help` import it."""

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

DEFAULT_CACHE_DIR = Path.home() / ".cache" / "bcssn-sim"
"""Where bcssn-sim keeps what it builds once and reuses (ONNX exports, the C# client's build, zenoh-c), unless
its settings name another root (``BCSSN_CACHE_DIR``)."""


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` so readers see either the old file or the complete new one."""
    payload = data.encode() if isinstance(data, str) else data
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # make the rename itself durable
    finally:
        os.close(dir_fd)


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of the file's bytes, read in 1 MiB pieces (checkpoints are tens of MB)."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        while piece := handle.read(1 << 20):
            digest.update(piece)
    return digest.hexdigest()


def checkpoint_config_path(weights_path: Path) -> Path:
    """The JSON config beside a checkpoint's weights: ``X.safetensors`` -> ``X.json``."""
    return weights_path.with_suffix(".json")


@dataclass(frozen=True)
class CheckpointDigests:
    """SHA-256 of a checkpoint's weights and of the config beside them; None for a file that is not there
    (no checkpoint, or one that the server will refuse in its own words)."""

    weights: str | None = None
    config: str | None = None

    @classmethod
    def of(cls, weights_path: Path | None) -> "CheckpointDigests":
        if weights_path is None:
            return cls()
        config_path = checkpoint_config_path(weights_path)
        return cls(
            weights=file_sha256(weights_path) if weights_path.is_file() else None,
            config=file_sha256(config_path) if config_path.is_file() else None,
        )
