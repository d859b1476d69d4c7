"""The planner interface: the public API a plug-in planner implements (PLANNER_API_VERSION).

A planner is any object with

- ``name: str`` — what the server reports (ServerInfo.planner) and what evaluation JSON is labelled with;
- ``needs_raster: bool`` — True: every ``PlanningInput.raster`` is a (224, 224, 5) float32 array;
- ``plan(batch: list[PlanningInput]) -> np.ndarray`` — shape (B, 12, 3), finite: row i is the plan for
  ``batch[i]``, waypoint k is the ego's pose at t = 0.1 * (k + 1) s (k = 0..11) as x_m, y_m, yaw_rad in the
  ego frame of that observation (origin at the ego's centre, x forward along its heading, y to its left,
  yaw counter-clockwise from +x, radians) — l5kit's ordering of a raster planner's output;
- ``api_version: str`` — required of plug-ins (not of the built-ins): the PLANNER_API_VERSION it was
  written against. Another major version is refused when the planner is built; minor ones are accepted.

Frames and units of the input: ``PlanningInput.scene`` (model.scene.SceneFrame) and ``road_map``
(model.scene.RoadMap) are in the planner world frame (x forward at the origin, y left, z up; metres,
seconds, m/s, radians counter-clockwise); the raster is l5kit's ``py_semantic`` layout with history 0:
channels [agents, ego, map R, G, B] in [0, 1], HWC, 0.5 m per pixel, the ego's centre at image[112, 56]
(row, column) facing right (+x), its left up; one deliberate difference from l5kit: the map background is
black, not white (model.raster has the exact pixel formula). ``PlanningInput.vehicle`` (API 1.1) is the ego
vehicle of the world's hello (unity_protocol.messages.VehicleParams), or None offline.

Batching is part of the interface because the server plans all worlds whose observations arrived
together in one call (one forward pass for a network). The server calls ``plan`` from one thread at
a time, and gives up on a call that exceeds its budget (ServerSettings.planner_budget_ms): the worlds
of that batch are answered ``planner_timeout``, a wrong shape, NaN or an exception ``planner_failed``.
"""

import os
import re
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from model.scene import RoadMap, SceneFrame
from unity_protocol.messages import TRAJECTORY_DT_S as TRAJECTORY_DT_S  # the contract's, re-exported for plug-ins
from unity_protocol.messages import TRAJECTORY_STEPS as TRAJECTORY_STEPS
from unity_protocol.messages import VehicleParams

PLANNER_API_VERSION = "1.1.0"
"""Semver of this interface. MAJOR changes break plug-ins (they are refused); MINOR ones only add."""


@dataclass(frozen=True)
class PlanningInput:
    """One world's request: the scene, its map, a raster when the planner needs one, and the world's vehicle.

    ``raster`` is (224, 224, 5) float32 in [0, 1] (see model.raster), rendered by the caller
    with the same code as training data, or sent pre-rendered by the world. ``vehicle`` is the ego vehicle
    the world announced in its hello (API 1.1); None where no world announced one (offline use).
    """

    scene: SceneFrame
    road_map: RoadMap
    raster: np.ndarray | None = None
    vehicle: VehicleParams | None = None


@runtime_checkable
class Planner(Protocol):
    """``plan`` returns (B, 12, 3) float64: x_m, y_m, yaw_rad of the ego at t = 0.1 s .. 1.2 s, ego frame."""

    name: str
    needs_raster: bool

    def plan(self, batch: list[PlanningInput]) -> np.ndarray: ...


class PlannerApiMismatch(ValueError):
    """A plug-in written against another major version of the planner interface."""


def check_api_version(declared: object, origin: str) -> None:
    """Refuse a plug-in whose ``api_version`` is missing, malformed, or of another major version than ours."""
    parts = declared.split(".") if isinstance(declared, str) else []
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        raise PlannerApiMismatch(
            f"{origin}: api_version must be a MAJOR.MINOR.PATCH string (this bcssn-sim "
            f"implements {PLANNER_API_VERSION}), got {declared!r}"
        )
    if parts[0] != PLANNER_API_VERSION.split(".")[0]:
        raise PlannerApiMismatch(
            f"{origin}: written for planner API {declared}, this bcssn-sim implements "
            f"{PLANNER_API_VERSION} (another major version)"
        )


def planning_input(
    planner: Planner,
    scene: SceneFrame,
    road_map: RoadMap,
    raster: np.ndarray | None = None,
    vehicle: VehicleParams | None = None,
) -> PlanningInput:
    """``planner``'s request for ``scene`` by a world driving ``vehicle``: the world's ``raster`` when it sent
    one, else one rendered here with the training data's code (model.raster) if the planner needs it, its map
    channels cut out of the map drawn once per map (within the tolerance tests/test_raster.py sets)."""
    if raster is None and planner.needs_raster:
        from model.raster import rasterize  # torch-free, but only raster planners pay its import

        raster = rasterize(scene, road_map, cut_from_layer=True)
    return PlanningInput(scene=scene, road_map=road_map, raster=raster, vehicle=vehicle)


PLANNER_THREADS_ENV = "BCSSN_PLANNER_THREADS"


def planner_threads() -> int | None:
    """Intra-op threads for a network planner (torch or ONNX Runtime), from ``BCSSN_PLANNER_THREADS``.

    ``eval`` and ``demo`` set it for their server: the cores the world processes leave. None: the backend's
    default (all cores)."""
    return _positive_int_env(PLANNER_THREADS_ENV)


PLANNER_DEVICE_ENV = "BCSSN_PLANNER_DEVICE"
_DEVICE_PATTERN = re.compile(r"cpu|cuda(:\d{1,2})?|mps")


def check_device_name(name: str) -> str:
    """``name`` if it is a device a network planner can be asked to run on: cpu, cuda, cuda:N or mps."""
    if not _DEVICE_PATTERN.fullmatch(name):
        raise ValueError(f"{name[:40]!r} is not a planner device: cpu, cuda, cuda:N or mps")
    return name


def planner_device() -> str:
    """The device of a network planner, from ``BCSSN_PLANNER_DEVICE`` (default cpu, where it runs on ONNX
    Runtime; any other device runs torch, whole batches). ``eval`` and ``demo`` pass ``--planner-device`` this
    way; ``serve`` reads the variable."""
    value = os.environ.get(PLANNER_DEVICE_ENV, "cpu")
    try:
        return check_device_name(value)
    except ValueError as exc:
        raise ValueError(f"{PLANNER_DEVICE_ENV}: {exc}") from None


PLANNER_SPINNING_ENV = "BCSSN_PLANNER_SPINNING"


def planner_spinning() -> bool:
    """Whether ONNX Runtime's intra-op threads spin-wait for work between runs (1, its default) or sleep
    (``BCSSN_PLANNER_SPINNING=0``: for a machine where the planner's threads share cores with other work between
    its bursts). Only matters with more than one thread; on the 2-core machine, at 2 threads and 4 worlds,
    sleeping measured 0.88x and 1.03x of spinning (bench/bench_eval.py against a tree that spins): no gain."""
    value = os.environ.get(PLANNER_SPINNING_ENV, "1")
    if value not in ("0", "1"):
        raise ValueError(f"{PLANNER_SPINNING_ENV} must be 0 or 1, got {value[:40]!r}")
    return value == "1"


PLANNER_MICRO_BATCH_ENV = "BCSSN_PLANNER_MICRO_BATCH"
# On the CPU a raster network's time per sample grows with the batch once its activations leave the caches:
# BCSSN on ONNX Runtime at one thread, 64 rasters run whole took 1.1x to 3.1x their time in calls of 2, 16
# rasters 0.9x to 1.3x (three runs on the loaded 2-core machine, the last two bench/bench_micro_batch.py).
DEFAULT_MICRO_BATCH = 2


def planner_micro_batch() -> int:
    """How many rasters a CPU network planner runs per forward call (a batch is planned in chunks of it),
    from ``BCSSN_PLANNER_MICRO_BATCH``; default DEFAULT_MICRO_BATCH. ``eval`` and ``demo`` pass their
    ``--planner-micro-batch`` this way."""
    value = _positive_int_env(PLANNER_MICRO_BATCH_ENV)
    return DEFAULT_MICRO_BATCH if value is None else value


def _positive_int_env(name: str) -> int | None:
    value = os.environ.get(name)
    if value is None:
        return None
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
