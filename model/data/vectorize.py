"""The scene as polylines for the vectorized planner (Urban Driver's input), numpy only.

Every polyline has ``POINTS_PER_POLYLINE`` points; each point carries (x, y, dir_x, dir_y, vx, vy) in the
*anchored world frame* (the planner world frame translated so that ``anchor_xy`` is the origin: float32
stays exact near the ego on l5kit's city-sized coordinates). The ego-frame rotation is done later, in
torch (``model.networks.vectorized.ego_frame_features``), because the Urban Driver regime moves the ego
differentiably and needs the features as a function of its pose.

- Agents: the ``MAX_AGENTS`` nearest within ``RADIUS_M`` of the selection centre, each a history of
  ``POINTS_PER_POLYLINE`` poses 0.1 s apart, current first. Given the past frames (``history``: the zarr's in
  training, l5kit's sampling rule at scene starts; the world's observed scenes on the server,
  ``server.history``), each point is the agent's observed state in that frame (matched by track id: position,
  heading, velocity), with point mask 0 where the agent was not observed (the frame does not exist, or the
  agent was not in it), as l5kit's vectorizer gives ``history_availabilities``. Without them (checkpoints
  trained before observed histories, ``AGENT_HISTORIES``) the history is back-extrapolated at constant
  velocity from the current state.
- Map: lane centrelines, left and right boundaries and crosswalks resampled every
  ``MAP_POINT_SPACING_M`` and cut into segments of ``POINTS_PER_POLYLINE`` points; the ``MAX_MAP``
  segments nearest to the centre (within ``RADIUS_M``). Direction is the polyline's tangent, velocity 0.
- Static features per polyline: one-hot of ``POLYLINE_TYPES`` + extent (length, width) in metres.
Padding rows and points are zero with mask 0.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from model.scene import AGENT_CLASSES, MapCache, RoadMap, SceneFrame

if TYPE_CHECKING:  # the ego's history is built on torch tensors by the caller; this module runs without torch
    import torch

POINTS_PER_POLYLINE = 10
HISTORY_DT_S = 0.1
MAX_AGENTS = 24
MAX_MAP = 48
RADIUS_M = 50.0
MAP_POINT_SPACING_M = 2.0
MAP_TYPES = ("centerline", "left_boundary", "right_boundary", "crosswalk")
POLYLINE_TYPES: tuple[str, ...] = ("ego", *AGENT_CLASSES, *MAP_TYPES)
POINT_DIMS = 6  # x_m, y_m, dir_x, dir_y, vx_mps, vy_mps
STATIC_DIMS = len(POLYLINE_TYPES) + 2  # type one-hot, length_m, width_m
NUM_POLYLINES = MAX_AGENTS + MAX_MAP  # without the ego, which is built from its (possibly simulated) pose
# How the agents' histories are made: the past frames' observed states, or (before those) constant velocity.
AGENT_HISTORIES: tuple[str, ...] = ("observed", "constant-velocity")

ArrayT = TypeVar("ArrayT", np.ndarray, "torch.Tensor")  # the history formula serves both


def history_offsets_s() -> np.ndarray:
    """(P,) seconds back in time of each history point: 0, 0.1, ..., 0.9."""
    return np.arange(POINTS_PER_POLYLINE) * HISTORY_DT_S


def constant_velocity_history(xy: ArrayT, velocity: ArrayT, offsets_s: ArrayT) -> ArrayT:
    """(..., P, 2) positions ``offsets_s`` (P,) seconds ago of bodies at ``xy`` (..., 2) moving at
    ``velocity`` (..., 2). Pure arithmetic, so the same code builds agents (numpy) and the ego (torch)."""
    return xy[..., None, :] - velocity[..., None, :] * offsets_s[:, None]


def speed_along_heading_mps(velocity_mps: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """(...,) the component of world-frame velocities (..., 2) along headings (...,): the ego's speed input
    (its sideways part is left out: ``model.networks.vectorized.ego_frame_features`` says why)."""
    return velocity_mps[..., 0] * np.cos(yaw_rad) + velocity_mps[..., 1] * np.sin(yaw_rad)


def one_hot_type(name: str) -> np.ndarray:
    row = np.zeros(len(POLYLINE_TYPES), dtype=np.float32)
    row[POLYLINE_TYPES.index(name)] = 1.0
    return row


@dataclass(frozen=True)
class WorldPolylines:
    """Agents then map segments, ``NUM_POLYLINES`` rows: ``points`` (N, P, 6), ``point_mask`` (N, P),
    ``static`` (N, STATIC_DIMS), all float32, anchored world frame."""

    points: np.ndarray
    point_mask: np.ndarray
    static: np.ndarray


@dataclass(frozen=True)
class MapSegments:
    """Every segment of one map: ``points`` (S, P, 4) world x, y, dir_x, dir_y; ``point_mask`` (S, P);
    ``static`` (S, STATIC_DIMS)."""

    points: np.ndarray
    point_mask: np.ndarray
    static: np.ndarray


def _resample(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """(K, 2) polyline -> points every ``spacing_m`` along it (its last point kept)."""
    pts = np.asarray(points, dtype=np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0.0:
        return pts[:1]
    stations = np.append(np.arange(0.0, s[-1], spacing_m), s[-1])
    return np.stack([np.interp(stations, s, pts[:, 0]), np.interp(stations, s, pts[:, 1])], axis=-1)


def _segments(points: np.ndarray, kind: str) -> list[tuple[np.ndarray, str]]:
    """Cut one resampled polyline into pieces of at most P points; consecutive pieces share a point."""
    step = POINTS_PER_POLYLINE - 1
    return [(points[i : i + POINTS_PER_POLYLINE], kind) for i in range(0, max(len(points) - 1, 1), step)]


def map_segments(road_map: RoadMap) -> MapSegments:
    """All segments of ``road_map`` (``world_polylines`` keeps them per map object)."""
    pieces: list[tuple[np.ndarray, str]] = []
    sources = [
        (road_map.centerlines, "centerline"),
        (road_map.left_boundaries, "left_boundary"),
        (road_map.right_boundaries, "right_boundary"),
    ]
    for polylines, kind in sources:
        for line in polylines:
            pieces += _segments(_resample(line, MAP_POINT_SPACING_M), kind)
    for polygon in road_map.crosswalks:
        closed = np.concatenate([polygon, polygon[:1]])
        pieces += _segments(_resample(closed, MAP_POINT_SPACING_M), "crosswalk")
    count = len(pieces)
    points = np.zeros((count, POINTS_PER_POLYLINE, 4), dtype=np.float64)
    mask = np.zeros((count, POINTS_PER_POLYLINE), dtype=np.float32)
    static = np.zeros((count, STATIC_DIMS), dtype=np.float32)
    for row, (piece, kind) in enumerate(pieces):
        k = len(piece)
        tangent = np.gradient(piece, axis=0) if k > 1 else np.array([[1.0, 0.0]])
        tangent = tangent / np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
        points[row, :k, :2], points[row, :k, 2:] = piece, tangent
        mask[row, :k] = 1.0
        static[row, : len(POLYLINE_TYPES)] = one_hot_type(kind)
    return MapSegments(points=points, point_mask=mask, static=static)


_MAP_SEGMENTS: MapCache[MapSegments] = MapCache()  # each map's segments, while the map lives


def _nearest(distances_m: np.ndarray, limit: int) -> np.ndarray:
    """Indices of the ``limit`` smallest distances within RADIUS_M, nearest first."""
    inside = np.nonzero(distances_m <= RADIUS_M)[0]
    return inside[np.argsort(distances_m[inside], kind="stable")[:limit]]


def observed_agent_history(
    scene: SceneFrame, agents: np.ndarray, history: Sequence[SceneFrame | None]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The observed states of ``scene``'s agents ``agents`` (indices) in the scene and its past frames
    ``history`` (newest first, None: not observed; at most P - 1, missing ones not observed): (A, P, 2) world
    positions, (A, P) yaws, (A, P, 2) velocities, (A, P) float32 1 where the agent was in that frame."""
    count = len(agents)
    xy = np.zeros((count, POINTS_PER_POLYLINE, 2))
    yaw = np.zeros((count, POINTS_PER_POLYLINE))
    velocity = np.zeros((count, POINTS_PER_POLYLINE, 2))
    seen = np.zeros((count, POINTS_PER_POLYLINE), dtype=np.float32)
    ids = scene.agents_track_id[agents]
    for j, frame in enumerate([scene, *history[: POINTS_PER_POLYLINE - 1]]):
        if frame is None or len(frame.agents_track_id) == 0:
            continue
        order = np.argsort(frame.agents_track_id, kind="stable")
        sorted_ids = frame.agents_track_id[order]
        at = np.minimum(np.searchsorted(sorted_ids, ids), len(sorted_ids) - 1)
        found = sorted_ids[at] == ids
        rows = order[at[found]]
        xy[found, j] = frame.agents_xy_m[rows]
        yaw[found, j] = frame.agents_yaw_rad[rows]
        velocity[found, j] = frame.agents_velocity_mps[rows]
        seen[found, j] = 1.0
    return xy, yaw, velocity, seen


def world_polylines(
    scene: SceneFrame,
    road_map: RoadMap,
    anchor_xy_m: np.ndarray,
    center_xy_m: np.ndarray | None = None,
    history: Sequence[SceneFrame | None] | None = None,
) -> WorldPolylines:
    """The agents and map around ``center_xy_m`` (default: the scene's ego), translated by ``-anchor_xy_m``;
    the agents' histories observed in ``history`` (the past frames, newest first), or at constant velocity
    when it is None (see the module docstring)."""
    center = scene.ego_xy_m if center_xy_m is None else center_xy_m
    anchor = np.asarray(anchor_xy_m, dtype=np.float64)
    points = np.zeros((NUM_POLYLINES, POINTS_PER_POLYLINE, POINT_DIMS), dtype=np.float64)
    mask = np.zeros((NUM_POLYLINES, POINTS_PER_POLYLINE), dtype=np.float32)
    static = np.zeros((NUM_POLYLINES, STATIC_DIMS), dtype=np.float32)

    agents = _nearest(np.linalg.norm(scene.agents_xy_m - center, axis=1), MAX_AGENTS)
    count = len(agents)
    if history is None:
        velocity = scene.agents_velocity_mps[agents][:, None, :].repeat(POINTS_PER_POLYLINE, axis=1)
        yaw = scene.agents_yaw_rad[agents][:, None].repeat(POINTS_PER_POLYLINE, axis=1)
        anchored = constant_velocity_history(scene.agents_xy_m[agents] - anchor, velocity[:, 0], history_offsets_s())
        mask[:count] = 1.0
    else:
        xy, yaw, velocity, mask[:count] = observed_agent_history(scene, agents, history)
        anchored = xy - anchor
    points[:count, :, :2] = anchored
    points[:count, :, 2] = np.cos(yaw)
    points[:count, :, 3] = np.sin(yaw)
    points[:count, :, 4:] = velocity
    points[:count] *= mask[:count, :, None]  # points not observed stay exactly zero
    for row, (agent_class, extent) in enumerate(
        zip(scene.agents_class[agents], scene.agents_extent_m[agents], strict=True)
    ):
        static[row, : len(POLYLINE_TYPES)] = one_hot_type(AGENT_CLASSES[int(agent_class)])
        static[row, len(POLYLINE_TYPES) :] = extent

    segments = _MAP_SEGMENTS.get(road_map, lambda: map_segments(road_map))
    if len(segments.points):
        gap = np.hypot(segments.points[..., 0] - center[0], segments.points[..., 1] - center[1])
        nearest = _nearest(np.where(segments.point_mask > 0, gap, np.inf).min(axis=1), MAX_MAP)
        rows = slice(MAX_AGENTS, MAX_AGENTS + len(nearest))
        points[rows, :, :4] = segments.points[nearest]
        points[rows, :, :2] -= anchor
        points[rows] *= segments.point_mask[nearest][..., None]  # padding points stay exactly zero
        mask[rows] = segments.point_mask[nearest]
        static[rows] = segments.static[nearest]
    return WorldPolylines(points=points.astype(np.float32), point_mask=mask, static=static)
