"""Planner registry: name -> factory. The server, demo, eval and lane-keeping build planners only through here.

A ``--planner`` value is looked up in three places, in this order:

1. the built-ins below;
2. plug-ins: entry points of any installed distribution in the group ``bcssn_sim.planners``
   (``name = "package.module:factory"``; a built-in's name cannot be taken over);
3. ``package.module:factory`` itself: imported from the current directory or ``sys.path``, nothing installed.

A factory is called as ``factory(checkpoint)``, ``checkpoint`` a ``pathlib.Path`` or None (``--checkpoint``),
and returns a planner (the interface and its version: model.planners.base). What it returns is checked
before anyone plans with it; a plug-in must also declare a compatible ``api_version``. The built-in network
planners also take the ``PlannerRuntime`` (model.planners.runtime: threads, device, micro-batch, spinning,
ONNX cache) given to ``make_planner``; the rule-based ones and plug-ins do not.
"""

import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import cast

from model.planners.base import Planner, check_api_version
from model.planners.runtime import DEFAULT_RUNTIME, PlannerRuntime

ENTRY_POINT_GROUP = "bcssn_sim.planners"
BUILTIN = "built-in"
Factory = Callable[[Path | None], Planner]  # a plug-in's
BuiltinFactory = Callable[[Path | None, PlannerRuntime], Planner]


class PlannerLoadError(ValueError):
    """A planner name that resolves to nothing, or a factory that did not give a usable planner."""


def _expert(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.expert import ExpertPlanner

    return ExpertPlanner()


def _constant_velocity(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.constant_velocity import ConstantVelocityPlanner

    return ConstantVelocityPlanner()


def _bcssn(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.learned import NetworkPlanner, default_checkpoint_path

    return NetworkPlanner(checkpoint or default_checkpoint_path(), runtime=runtime)


def _network(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.learned import NetworkPlanner

    if checkpoint is None:
        raise ValueError("planner 'network' needs --checkpoint (any trained network: bcssn, resnet50, repvgg, vit)")
    return NetworkPlanner(checkpoint, runtime=runtime)


def _onnx(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.onnx import OnnxRasterPlanner

    if checkpoint is None:
        raise ValueError(
            "planner 'onnx' needs --checkpoint MODEL.onnx (l5kit's raster planner signature: "
            "float32 N x 5 x 224 x 224 in, N x 36 or N x 12 x 3 out)"
        )
    return OnnxRasterPlanner(checkpoint, runtime)


def _ml_planner(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.ml_planner import ml_planner

    return ml_planner(checkpoint, runtime)


def _safetynet(checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    from model.planners.ml_planner import safetynet

    return safetynet(checkpoint, runtime)


@dataclass(frozen=True)
class PlannerEntry:
    """Where a planner name comes from. ``needs_raster`` None: a plug-in's, known once its factory is loaded.
    ``load`` gives the factory; a built-in's (``builtin_factory``) also takes the runtime."""

    name: str
    origin: str
    load: Callable[[], Factory]
    needs_raster: bool | None = None
    description: str = ""
    builtin_factory: BuiltinFactory | None = None

    @property
    def builtin(self) -> bool:
        return self.origin == BUILTIN


def _builtin(name: str, factory: BuiltinFactory, needs_raster: bool, description: str) -> PlannerEntry:
    return PlannerEntry(
        name, BUILTIN, lambda: partial(_at_default_runtime, factory), needs_raster, description, factory
    )


def _at_default_runtime(factory: BuiltinFactory, checkpoint: Path | None) -> Planner:
    return factory(checkpoint, DEFAULT_RUNTIME)


BUILTINS: dict[str, PlannerEntry] = {
    entry.name: entry
    for entry in (
        _builtin("expert", _expert, False, "rule-based, privileged state: lane following, IDM gaps, yielding"),
        _builtin("constant-velocity", _constant_velocity, False, "keeps the ego's velocity for 1.2 s"),
        _builtin("bcssn", _bcssn, True, "the shipped BCSSN checkpoint, or --checkpoint"),
        _builtin("network", _network, True, "any checkpoint of `bcssn-sim train` (--checkpoint; its config names it)"),
        _builtin("onnx", _onnx, True, "any ONNX model with l5kit's raster planner signature (--checkpoint MODEL.onnx)"),
        _builtin(
            "ml-planner",
            _ml_planner,
            False,
            "Vitelli et al.'s ML Planner: a vectorized network trained with bc-perturb (--checkpoint)",
        ),
        _builtin("safetynet", _safetynet, False, "SafetyNet: ml-planner through the safety layer (--checkpoint)"),
    )
}


def plugin_entries() -> list[PlannerEntry]:
    """Every entry point in ENTRY_POINT_GROUP of the installed distributions (not loaded yet)."""
    return [PlannerEntry(ep.name, _plugin_origin(ep), ep.load) for ep in entry_points(group=ENTRY_POINT_GROUP)]


def _plugin_origin(ep: EntryPoint) -> str:
    dist = ep.dist
    return f"plug-in {dist.name} {dist.version} ({ep.value})" if dist is not None else f"plug-in ({ep.value})"


def module_entry(spec: str) -> PlannerEntry:
    """``package.module:factory``, imported from the current directory or sys.path when it is built."""
    return PlannerEntry(spec, f"module {spec}", lambda: _import_factory(spec))


def _import_factory(spec: str) -> Factory:
    module_name, _, attribute = spec.partition(":")
    if not module_name or not attribute:
        raise PlannerLoadError(f"planner {spec!r}: expected package.module:factory")
    if os.getcwd() not in sys.path:  # as `python -m` does, so a module beside the user's files is found
        sys.path.insert(0, os.getcwd())
    try:
        target: object = importlib.import_module(module_name)
    except ImportError as exc:
        raise PlannerLoadError(
            f"planner {spec!r}: cannot import {module_name!r} from the current directory or sys.path: {exc}"
        ) from exc
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise PlannerLoadError(f"planner {spec!r}: {module_name} has no attribute {attribute!r}")
        target = getattr(target, part)
    # what the user named is called as a factory when the planner is built; checked_planner checks its result
    return cast(Factory, target)


def find_planner(name: str) -> PlannerEntry:
    """The entry ``name`` refers to: a built-in, an installed plug-in, or a ``module:factory``."""
    if name in BUILTINS:
        return BUILTINS[name]
    installed = plugin_entries()
    plugins = [entry for entry in installed if entry.name == name]
    if len(plugins) > 1:
        raise PlannerLoadError(f"planner {name!r} is registered twice: {'; '.join(e.origin for e in plugins)}")
    if plugins:
        return plugins[0]
    if ":" in name:
        return module_entry(name)
    known = [*BUILTINS, *sorted({entry.name for entry in installed})]
    raise PlannerLoadError(
        f"unknown planner {name!r}; known: {', '.join(known)} (or package.module:factory; "
        f"`bcssn-sim planners` lists them)"
    )


def make_planner(
    name: str, checkpoint: Path | None = None, safety: bool = False, runtime: PlannerRuntime | None = None
) -> Planner:
    """Build a planner by name (see the module docstring) and check that it is one; ``safety`` wraps it in the
    safety layer (model.planners.safety); ``runtime``: how a built-in network planner runs (None: the
    defaults, ``PlannerRuntime()``)."""
    planner = _make_planner(name, checkpoint, runtime or DEFAULT_RUNTIME)
    if not safety:
        return planner
    from model.planners.safety import SafetyLayer

    return SafetyLayer(planner)


def _make_planner(name: str, checkpoint: Path | None, runtime: PlannerRuntime) -> Planner:
    entry = find_planner(name)
    if entry.builtin_factory is not None:
        return checked_planner(entry.builtin_factory(checkpoint, runtime), entry)
    try:
        factory = entry.load()
    except ImportError as exc:
        raise PlannerLoadError(f"planner {name!r} ({entry.origin}): cannot import its factory: {exc}") from exc
    if not callable(factory):
        raise PlannerLoadError(
            f"planner {name!r} ({entry.origin}): the factory is a {type(factory).__name__}, not callable"
        )
    return checked_planner(factory(checkpoint), entry)


def checked_planner(planner: object, entry: PlannerEntry) -> Planner:
    """``planner`` if it has the interface's attributes (and, from a plug-in, a compatible api_version)."""
    where = f"planner {entry.name!r} ({entry.origin})"
    problems = []
    if not callable(getattr(planner, "plan", None)):
        problems.append("no plan(batch) method")
    if not isinstance(getattr(planner, "needs_raster", None), bool):
        problems.append("needs_raster is not a bool")
    name = getattr(planner, "name", None)
    if not isinstance(name, str) or not name:
        problems.append("name is not a non-empty str")
    if problems:
        raise PlannerLoadError(
            f"{where}: the factory returned a {type(planner).__name__} that is not a planner: "
            f"{'; '.join(problems)} (see model.planners.base)"
        )
    if not entry.builtin:
        check_api_version(getattr(planner, "api_version", None), where)
    return cast(Planner, planner)  # it has the Protocol's attributes: checked above


DEFAULT_PLANNER = "bcssn"
