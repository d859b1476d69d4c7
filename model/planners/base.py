"""The planner interface: the public API a plug-in planner implements (PLANNER_API_VERSION).

A planner is any object with

- ``name: str`` — what the server reports (ServerInfo.planner) and what evaluation JSON is labelled with;
- ``needs_raster: bool`` — True: every ``PlanningInput.raster`` is a (224, 224, C) float32 array (C = 5, or
  2 (k + 1) + 3 for a ``raster_config`` with k history frames);
- ``plan(batch: list[PlanningInput]) -> np.ndarray`` — shape (B, 12, 3), finite: row i is the plan for
  ``batch[i]``, waypoint k is the ego's pose at t = 0.1 * (k + 1) s (k = 0..11) as x_m, y_m, yaw_rad in the
  ego frame of that observation (origin at the ego's centre, x forward along its heading, y to its left,
  yaw counter-clockwise from +x, radians) — l5kit's ordering of a raster planner's output;
- ``api_version: str`` — required of plug-ins (not of the built-ins): the PLANNER_API_VERSION it was
  written against. Another major version is refused when the planner is built; minor ones are accepted;
- ``raster_config: model.raster.RasterConfig`` — optional (API 1.2): the geometry and style of the rasters the
  planner reads (a network's is in its checkpoint, e.g. ``RasterConfig(style="l5kit")`` for one trained on
  l5kit's own drawing); ``PlanningInput.raster`` is rendered so. Absent: ``model.raster.DEFAULT_CONFIG``;
- ``history: HistoryRequest`` — optional (API 1.3): how many past frames the planner reads and how far apart
  (in 0.1 s history steps); ``PlanningInput.history`` holds them. Absent: a raster planner gets its
  ``raster_config``'s history (``history_num_frames``, ``history_step_size``), any other planner none.

Frames and units of the input: ``PlanningInput.scene`` (model.scene.SceneFrame) and ``road_map``
(model.scene.RoadMap) are in the planner world frame (x forward at the origin, y left, z up; metres,
seconds, m/s, radians counter-clockwise); the raster is l5kit's ``py_semantic`` layout with history 0:
channels [agents, ego, map R, G, B] in [0, 1], HWC, 0.5 m per pixel, the ego's centre at image[112, 56]
(row, column) facing right (+x), its left up; in the default style one deliberate difference from l5kit: the
map background is black, not white (model.raster has the exact pixel formula and the l5kit style).
``PlanningInput.vehicle`` (API 1.1) is the ego vehicle of the world's hello
(unity_protocol.messages.VehicleParams), or None offline. ``PlanningInput.history`` (API 1.3) are the
world's observed scenes of the frames asked for, newest first, None where a frame was not observed (before
the episode's first step, or skipped): the server keeps them per world (server.history, which says how
frames are matched in time), an episode's map and a hello start them afresh. A raster with history is
l5kit's layout: the agents of each frame (current first), the ego of each, then the map (model.raster).

Batching is part of the interface because the server plans all worlds whose observations arrived
together in one call (one forward pass for a network). The server calls ``plan`` from one thread at
a time, and gives up on a call that exceeds its budget (ServerSettings.planner_budget_ms): the worlds
of that batch are answered ``planner_timeout``, a wrong shape, NaN or an exception ``planner_failed``.
"""

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from model.planners.runtime import check_device_name as check_device_name  # its old home (bcssn_sim.cli.arguments)
from model.scene import RoadMap, SceneFrame
from unity_protocol.messages import TRAJECTORY_DT_S as TRAJECTORY_DT_S  # the contract's, re-exported for plug-ins
from unity_protocol.messages import TRAJECTORY_STEPS as TRAJECTORY_STEPS
from unity_protocol.messages import VehicleParams

if TYPE_CHECKING:
    from model.raster import RasterConfig

PLANNER_API_VERSION = "1.3.0"
"""Semver of this interface. MAJOR changes break plug-ins (they are refused); MINOR ones only add."""


@dataclass(frozen=True)
class HistoryRequest:
    """The past a planner reads (API 1.3): ``num_frames`` frames, ``step_size`` 0.1 s history steps apart."""

    num_frames: int = 0
    step_size: int = 1

    def __post_init__(self) -> None:
        if self.num_frames < 0 or self.step_size < 1:
            raise ValueError(f"history of {self.num_frames} frames every {self.step_size} steps: need >= 0 and >= 1")


NO_HISTORY = HistoryRequest()


@dataclass(frozen=True)
class PlanningInput:
    """One world's request: the scene, its map, a raster when the planner needs one, the world's vehicle and
    the past frames the planner asked for.

    ``raster`` is (224, 224, C) float32 in [0, 1] (see model.raster; C = 5 without history), rendered by the
    caller with the same code as training data in the planner's ``raster_config``, or sent pre-rendered by the
    world. ``vehicle`` is the ego vehicle the world announced in its hello (API 1.1); None where no world
    announced one (offline use). ``history`` (API 1.3): the ``planner_history`` frames before ``scene``, newest
    first, None for a frame not observed; empty for a planner that asks for none (or offline, no past known).
    """

    scene: SceneFrame
    road_map: RoadMap
    raster: np.ndarray | None = None
    vehicle: VehicleParams | None = None
    history: tuple[SceneFrame | None, ...] = ()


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
    history: tuple[SceneFrame | None, ...] = (),
) -> PlanningInput:
    """``planner``'s request for ``scene`` by a world driving ``vehicle``, after the ``history`` frames (newest
    first, as ``planner_history`` asks for them): the world's ``raster`` when it sent one of the planner's
    channels, else one rendered here with the training data's code (model.raster) in the planner's
    ``planner_raster_config`` if the planner needs it, its past frames from ``history``, its map channels cut
    out of the map drawn once per map (within the tolerance tests/test_raster.py sets)."""
    if planner.needs_raster:
        config = planner_raster_config(planner)
        # a world's raster is history 0 (the wire's shape): a planner that reads history gets one drawn here
        if raster is None or raster.shape[-1] != config.num_channels:
            from model.raster import rasterize  # torch-free, but only raster planners pay its import

            raster = rasterize(scene, road_map, config, cut_from_layer=True, history=history)
    return PlanningInput(scene=scene, road_map=road_map, raster=raster, vehicle=vehicle, history=history)


def planner_history(planner: object) -> HistoryRequest:
    """The past ``planner`` reads: its ``history`` (API 1.3), else its raster's, else none. A raster planner
    that declares another history than its raster draws is refused (its raster could not be drawn)."""
    declared = getattr(planner, "history", None)
    if declared is not None and not isinstance(declared, HistoryRequest):
        raise TypeError(f"planner {getattr(planner, 'name', planner)!r}: history is no HistoryRequest")
    if not getattr(planner, "needs_raster", False):
        return declared or NO_HISTORY
    raster = planner_raster_config(planner)
    drawn = HistoryRequest(raster.history_num_frames, raster.history_step_size)
    if declared is not None and declared != drawn:
        raise TypeError(
            f"planner {getattr(planner, 'name', planner)!r}: history {declared} but its raster_config draws {drawn}"
        )
    return drawn


def planner_raster_config(planner: object) -> "RasterConfig":
    """The raster geometry and style ``planner`` declares (its ``raster_config``), else the default."""
    from model.raster import DEFAULT_CONFIG, RasterConfig

    declared = getattr(planner, "raster_config", None)
    if declared is None:
        return DEFAULT_CONFIG
    if not isinstance(declared, RasterConfig):
        raise TypeError(f"planner {getattr(planner, 'name', planner)!r}: raster_config is no model.raster.RasterConfig")
    return declared
