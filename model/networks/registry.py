"""Name -> (config class, constructor). A network is built from its config alone, so a checkpoint's
JSON (name + config) is enough to rebuild it."""

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from pydantic import BaseModel, ConfigDict
from torch import nn

if TYPE_CHECKING:
    from model.raster import RasterConfig

ModuleT = TypeVar("ModuleT", bound=type[nn.Module])


class NetworkConfig(BaseModel):
    """Base of every network config: immutable, unknown keys rejected (a typo must not pass silently)."""

    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class _Entry:
    config_cls: type[NetworkConfig]
    build: Callable[[Any], nn.Module]


_REGISTRY: dict[str, _Entry] = {}


def register_network(name: str, config_cls: type[NetworkConfig]) -> Callable[[ModuleT], ModuleT]:
    """Class decorator: ``cls(config)`` becomes ``create_network(name, **overrides)``."""

    def decorate(cls: ModuleT) -> ModuleT:
        if name in _REGISTRY:
            raise ValueError(f"network {name!r} registered twice")
        _REGISTRY[name] = _Entry(config_cls, cls)
        return cls

    return decorate


def list_networks(raster_only: bool = False) -> list[str]:
    """Registered names; ``raster_only``: those that take a (B, 5, 224, 224) raster (not the vectorized one)."""
    return sorted(
        name for name, entry in _REGISTRY.items() if not raster_only or getattr(entry.build, "needs_raster", True)
    )


def _entry(name: str) -> _Entry:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown network {name!r}; known: {', '.join(list_networks())}") from None


def network_config(name: str, **overrides: Any) -> NetworkConfig:
    """The validated config of ``name`` with ``overrides`` applied (unknown keys are an error)."""
    return _entry(name).config_cls(**overrides)


def create_network(name: str, **overrides: Any) -> nn.Module:
    """Build network ``name``, freshly initialised; ``overrides`` replace fields of its default config.
    ``model.networks.create_model`` builds through here and also loads a checkpoint's weights."""
    return _entry(name).build(network_config(name, **overrides))


def raster_input_overrides(name: str, raster: "RasterConfig") -> dict[str, Any]:
    """The config fields that make network ``name`` read the rasters of ``raster``: its input channels, and
    BCSSN's BIFR sub-graphs (the agents of every frame, the ego of every frame, the map). Empty for a network
    without a raster input (the vectorized one)."""
    fields = _entry(name).config_cls.model_fields
    frames = raster.history_num_frames + 1
    overrides: dict[str, Any] = {}
    if "in_channels" in fields:
        overrides["in_channels"] = raster.num_channels
    if "channel_groups" in fields:
        overrides["channel_groups"] = (
            tuple(range(frames)),
            tuple(range(frames, 2 * frames)),
            tuple(range(2 * frames, raster.num_channels)),
        )
    return overrides
