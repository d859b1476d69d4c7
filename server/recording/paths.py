"""Where a recording keeps what: the entity paths and the columns of the rows read back, defined once.

The writer logs to these paths and the reader finds them here, so the two cannot drift apart. ``{w}``
is the world id, escaped as one path part; ``{e}`` is ``ep<episode id>``. The kind of data comes
first, so that the default blueprint selects each view with one ``/**`` query (Rerun's queries take no
wildcard inside a path):

    scene                                 static: Z-up view coordinates, class annotation context
    scene/{w}/{e}/ego                     Boxes3D, world frame (metres; yaw as a rotation about +z)
    scene/{w}/{e}/agents                  Boxes3D, one per agent; class id = AgentLabel, label = track id
    scene/{w}/{e}/plan                    LineStrips3D, the planned trajectory in the world frame
    scene/{w}/{e}/replan                  LineStrips3D, `replan`'s: another planner's plan for the same observation
    scene/{w}/{e}/path/{k}                LineStrips3D, the driven path in segments of PATH_SEGMENT_POINTS
    scene/{w}/{e}/collisions              Points3D at the ego, every collision of the episode so far (label = type)
    scene/{w}/{e}/infractions             Points3D where each infraction peaked, logged at its first step (label = what)
    scene/{w}/{e}/camera/{id}             Transform3D camera -> world (X_world = R X_camera + T)
    scene/{w}/{e}/camera/{id}/image       Pinhole (OpenCV axes; when the intrinsics change), JPEG image
    scene/{w}/{e}/camera/{id}/image/detections   Points2D, the camera's detections (pixels)
    raster/{w}/{e}                        Image: RGB composite of the BEV raster (map RGB, agents, ego)
    signals/speed_mps/{w}/{e}             Scalars, |v| of the ego; one row per recorded step
    signals/steering_rad/{w}/{e}          Scalars, commanded front-wheel angle (left +)
    signals/controls_n/{w}/{e}            Scalars [drive, brake]: commanded forces
    signals/forces_n/{w}/{e}              Scalars, the caller's forces (drive, brake, drag, ...) by name
    signals/latency_ms/{w}/{e}            Scalars, planner latency
    signals/safety_ttc_s/{w}/{e}          Scalars, the safety layer's predicted time to collision (when it has one)
    signals/replan_ade_m/{w}/{e}          Scalars, `replan`'s: mean displacement of the new plan from the logged one
    events/{w}                            TextLog: episode start / end, collisions, infractions, safety replacements,
                                          errors
    episodes/{w}/{e}                      AnyValues EpisodeRow
    episodes/{w}/{e}/collisions           AnyValues CollisionRow
    episodes/{w}/{e}/safety               AnyValues SafetyRow: the safety layer's verdict, every step it ran
    episodes/{w}/{e}/infractions          AnyValues InfractionRow: one per infraction, at its first step
    episodes/{w}/{e}/driving              AnyValues DrivingRow: the episode's driving terms, computed by the recorder
    episodes/{w}/{e}/end                  AnyValues EndRow (the world's EpisodeEnd as JSON)
    errors/{w}                            AnyValues ErrorRow

``episodes/``, ``errors/`` and the speed series are what the reader summarises; the rest is for people.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from enum import Enum
from typing import Any

import rerun as rr

SCENE = "scene"
RASTER = "raster"
SIGNALS = "signals"
EVENTS = "events"
EPISODES = "episodes"
ERRORS = "errors"


class Signal(str, Enum):
    """The time series under ``signals/``; the value is the path part (its unit in the name)."""

    SPEED = "speed_mps"
    STEERING = "steering_rad"
    CONTROLS = "controls_n"
    FORCES = "forces_n"
    LATENCY = "latency_ms"
    SAFETY_TTC = "safety_ttc_s"
    REPLAN_ADE = "replan_ade_m"


class EpisodeLeaf(str, Enum):
    """The rows under ``episodes/{w}/{e}/``."""

    COLLISIONS = "collisions"
    SAFETY = "safety"
    INFRACTIONS = "infractions"
    DRIVING = "driving"
    END = "end"


def part(text: str) -> str:
    """``text`` as one entity path part (escaped: a world id may hold ``/`` or ``:``)."""
    return rr.escape_entity_path_part(text)


def episode_part(world_id: str, episode_id: int) -> str:
    """``{w}/{e}``: the suffix that every per-episode path shares."""
    return f"{part(world_id)}/ep{episode_id}"


def scene(world_id: str, episode_id: int, *leaf: str) -> str:
    return "/".join((SCENE, episode_part(world_id, episode_id), *leaf))


def raster(world_id: str, episode_id: int) -> str:
    return f"{RASTER}/{episode_part(world_id, episode_id)}"


def signal(kind: Signal, world_id: str, episode_id: int) -> str:
    return f"{SIGNALS}/{kind.value}/{episode_part(world_id, episode_id)}"


def signal_origin(kind: Signal) -> str:
    """The blueprint origin of one time series view: every world's and episode's line of ``kind``."""
    return f"/{SIGNALS}/{kind.value}"


def events(world_id: str) -> str:
    return f"{EVENTS}/{part(world_id)}"


def errors(world_id: str) -> str:
    return f"{ERRORS}/{part(world_id)}"


def episode(world_id: str, episode_id: int, leaf: EpisodeLeaf | None = None) -> str:
    base = f"{EPISODES}/{episode_part(world_id, episode_id)}"
    return base if leaf is None else f"{base}/{leaf.value}"


# ----- reading paths back --------------------------------------------------------------------------

SPEED_PREFIX = f"/{SIGNALS}/{Signal.SPEED.value}/"
SUMMARY_CONTENT = [f"+ /{EPISODES}/**", f"+ /{ERRORS}/**", f"+ {SPEED_PREFIX}**"]
"""The content filter of what the summary reads (``RrdReader.stream().filter(content=...)``)."""


def episode_key_of_speed(entity: str) -> str:
    """``/signals/speed_mps/{w}/{e}`` -> ``/episodes/{w}/{e}``, the key the episode's rows share."""
    return f"/{EPISODES}/{entity[len(SPEED_PREFIX) :]}"


def episode_leaf(entity: str) -> tuple[str, EpisodeLeaf | None]:
    """``/episodes/{w}/{e}[/leaf]`` -> (``/episodes/{w}/{e}``, leaf or None for the episode's own row)."""
    parent, last = entity.rsplit("/", 1)
    try:
        return parent, EpisodeLeaf(last)
    except ValueError:
        return entity, None


def is_error(entity: str) -> bool:
    return entity.startswith(f"/{ERRORS}/")


# ----- the rows the reader reads: one dataclass each, whose field names are the columns ----------


@dataclass(frozen=True)
class Row:
    def values(self) -> dict[str, Any]:
        """The ``rr.AnyValues`` keyword arguments (None fields left out: Rerun has no null component)."""
        return {name: value for name, value in asdict(self).items() if value is not None}

    @classmethod
    def columns(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class EpisodeRow(Row):
    """``episodes/{w}/{e}``: identity, and once the episode started, scenario, seed and planner."""

    world_id: str
    episode_id: int
    scenario: str | None = None
    seed: int | None = None
    planner: str | None = None


@dataclass(frozen=True)
class CollisionRow(Row):
    """``episodes/{w}/{e}/collisions``: one row per step with collisions, one entry per collision."""

    track_id: list[int]
    collision_type: list[str]
    collision_sim_time_s: list[float]


@dataclass(frozen=True)
class SafetyRow(Row):
    """``episodes/{w}/{e}/safety``: the verdict of the server's safety layer on one step's plan."""

    safety_action: str
    safety_reason: str
    safety_ttc_s: float | None = None


@dataclass(frozen=True)
class InfractionRow(Row):
    """``episodes/{w}/{e}/infractions``: one infraction (``model.evaluation.infractions.Infraction``), logged at
    its first step; steps are the observations' own."""

    infraction_kind: str
    infraction_first_step: int
    infraction_last_step: int
    infraction_peak_step: int
    infraction_x_m: float
    infraction_y_m: float
    infraction_amount: float
    infraction_unit: str
    infraction_seconds: float
    infraction_detail: str


@dataclass(frozen=True)
class DrivingRow(Row):
    """``episodes/{w}/{e}/driving``: the episode's ``DrivingTerms`` (JSON) from the observations the server
    planned on and the episode's map; its presence says that the episode's infractions were computed."""

    driving_terms: str


@dataclass(frozen=True)
class EndRow(Row):
    """``episodes/{w}/{e}/end``: the world's EpisodeEnd (JSON) and the planner that drove."""

    episode_end: str
    planner: str


@dataclass(frozen=True)
class ErrorRow(Row):
    """``errors/{w}``: a message of the world that the server refused."""

    error_code: str
    error_message: str
