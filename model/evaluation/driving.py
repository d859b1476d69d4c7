"""Driving quality beyond collisions, per episode, from the episode's trace: what any world reports each step
(the Observation: ego pose, velocity and yaw rate, the agents' boxes, velocities and labels, the collisions
that began) and the episode's map (lanes with boundaries, direction of travel and speed limit, and the ego's
route). One pure function of the trace, ``driving_terms``, so every world is scored by the same code: the mock
world's episode loop (``world.loop.run_episode``) records the trace; a log-replay or external world's
observations make the same trace.

Metrics sit behind one interface (``DrivingMetric``: ``compute(context) -> dict of terms``) in one registry
(``METRICS``, ``metric_factory``), as Waymax's ``metric_factory``; the geometry they share (which lanes hold
each ego corner) is computed once per trace in ``TraceContext``. A term a world cannot measure is None and
its reason is in ``DrivingTerms.not_measured``, never 0 (red lights, stop lines and pedestrians at crossings:
the mock world has none yet).

Thresholds and rules, nuPlan's published values (nuplan-devkit ``docs/metrics_description.md``):
- drivable area: a step is off the drivable area when an ego corner lies more than 0.3 m
  (nuPlan's ``max_violation_threshold``) outside every lane;
- driving direction: the ego's centre's movement against its lane's direction over 1 s; the multiplier is 1
  up to 2 m, 0.5 up to 6 m, 0 beyond (the devkit's ``driving_direction_compliance_threshold`` 2 m and
  ``driving_direction_violation_threshold`` 6 m; its doc page says 1 m);
- speed limit: the limit of the ego's lane; nuPlan's term ``max(0, 1 - integral of the excess /
  (2.23 m/s * duration))`` (``max_overspeed_value_threshold`` = 2.23 m/s, 5 mph);
- comfort (``ego_is_comfortable``): longitudinal acceleration in [-4.05, 2.40] m/s^2, |lateral acceleration|
  <= 4.89 m/s^2, |yaw rate| <= 0.95 rad/s, |yaw acceleration| <= 1.93 rad/s^2, |longitudinal jerk| <= 4.13
  m/s^3, |jerk| <= 8.37 m/s^3; derivatives of the trace by a Savitzky-Golay filter (window 0.5 s, order 2:
  our choice; nuPlan also filters);
- time to collision: ego and agents projected at constant velocity and heading in 0.1 s steps up to 5 s, the
  first time the boxes overlap; agents ahead of the ego, and beside it only while the ego is not within one
  lane (changing lanes); not while the ego is stopped; an agent already hit is left out from then on; the term
  is 1 if the episode's minimum is at least 0.95 s (``least_min_ttc``), else 0;
- at fault (``no_ego_at_fault_collisions``): a collision is not the ego's when the ego was stopped (speed <=
  0.05 m/s) or was hit in its rear (l5kit's rear type), nor a side collision while the ego was within one lane;
  it is the ego's when the agent was stopped, when the ego's front hit it, or a side collision while the ego
  was across lanes or off the drivable area. nuPlan's multiplier is 0 with any at-fault collision with a
  vehicle or a vulnerable road user (every agent here is one of those).

Route and progress: the route is the map's ``route`` (lane ids, in order, end to end); progress is the furthest
arc length the ego's centre reached along it from its start. Route completion is that progress over the
route's *reference*: how far an ego driving at the lanes' speed limits from its start would have come in the
episode's time, capped at the route's end (the mock world's routes are longer than an episode can drive, so
"fraction of the whole route" would say nothing). nuPlan scores progress against the expert's on the same
scenario; that ratio is ``progress_vs_expert`` in ``bcssn-sim report --metrics`` (the expert's eval result
over the same episodes, episode by episode); the per-episode score uses the speed-limit reference (documented
deviation: no expert rollout is run inside an evaluation).

Composite scores, both always shown with their terms:
- nuPlan (closed-loop score): multipliers (no at-fault collision, drivable area, driving direction, making
  progress: progress ratio >= 0.2) times the weighted average of progress ratio (weight 5), time to collision
  within bound (5), speed-limit compliance (4) and comfort (2);
- CARLA (leaderboard driving score): route completion, less the share of the distance driven off the drivable
  area (CARLA's off-road rule), times the infraction penalty: 0.50 per collision with a pedestrian, 0.60 per
  vehicle, 0.65 per other (static) object, 0.70 per red light, 0.80 per stop sign (the last two not measured
  here: no traffic lights or stop signs in this world, so they do not lower the score and say so).
"""

from abc import ABC, abstractmethod
from bisect import bisect_right
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from itertools import chain
from operator import itemgetter
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, Field
from scipy.signal import savgol_filter

from model.polyline import _PATH_SEPARATION_M, Path, PathBundle, _complex, _project, concatenate, make_path, project
from model.scene import AGENT_CLASSES, MapCache, RoadMap, wrap_angle
from unity_protocol.messages import CollisionType, Observation

# nuPlan's published thresholds (nuplan-devkit docs/metrics_description.md; see the module docstring).
DRIVABLE_AREA_TOLERANCE_M = 0.3
DIRECTION_WINDOW_S = 1.0
DIRECTION_COMPLIANT_M = 2.0
DIRECTION_VIOLATION_M = 6.0
MAX_OVERSPEED_MPS = 2.23
SPEEDING_TOLERANCE_MPS = 0.01  # below this an excess is numerical (a planner at the limit), not speeding
COMFORT_LIMITS = {  # term -> nuPlan's bound (a minimum for min_lon_accel, a maximum for the others)
    "min_lon_accel_mps2": -4.05,
    "max_lon_accel_mps2": 2.40,
    "max_abs_lat_accel_mps2": 4.89,
    "max_abs_yaw_rate_radps": 0.95,
    "max_abs_yaw_accel_radps2": 1.93,
    "max_abs_lon_jerk_mps3": 4.13,
    "max_abs_mag_jerk_mps3": 8.37,
}
TTC_STEP_S = 0.1
TTC_HORIZON_S = 5.0
LEAST_MIN_TTC_S = 0.95
STOPPED_SPEED_MPS = 0.05
MIN_PROGRESS_RATIO = 0.2
SCORE_PROGRESS_THRESHOLD_M = 0.1
NUPLAN_WEIGHTS = {"progress": 5.0, "ttc": 5.0, "speed_limit": 4.0, "comfort": 2.0}
# CARLA leaderboard infraction penalties (per infraction, multiplied).
CARLA_PENALTIES = {"pedestrian": 0.50, "vehicle": 0.60, "other": 0.65, "red_light": 0.70, "stop_sign": 0.80}

LANE_CHANGE_MAX_S = 6.0  # a stretch across lanes that ends in another lane within this is a lane change
SMOOTHING_WINDOW_S = 0.5
_VEHICLES = {"car", "truck", "cyclist"}

_CLASS_INDEX = {name: k for k, name in enumerate(AGENT_CLASSES)}

NO_TRAFFIC_LIGHTS = "not measured (no traffic lights in this world)"
NO_STOP_LINES = "not measured (no stop lines in this world)"
NO_CROSSINGS = "not measured (no pedestrians at crossings in this world)"
NO_ROUTE = "not measured (the map has no route)"
NO_LANES = "not measured (the map has no lanes)"


# ---------------------------------------------------------------------------------------------------- the trace


@dataclass(frozen=True)
class AgentRows:
    """Every step's agents end to end (the per-step arrays of an ``EpisodeTrace`` concatenated): M rows."""

    step: np.ndarray  # (M,) the step of each row
    xy_m: np.ndarray  # (M, 2)
    yaw_rad: np.ndarray  # (M,)
    extent_m: np.ndarray  # (M, 2)
    velocity_mps: np.ndarray  # (M, 2)
    track_id: np.ndarray  # (M,)


@dataclass(frozen=True)
class EpisodeTrace:
    """An episode as the world reported it, T steps (T >= 1), world frame. ``agents_*`` hold one array per step
    (N_t rows each); ``collisions`` (step, track id, l5kit type) each agent once."""

    sim_time_s: np.ndarray  # (T,)
    ego_xy_m: np.ndarray  # (T, 2)
    ego_yaw_rad: np.ndarray  # (T,)
    ego_velocity_mps: np.ndarray  # (T, 2)
    ego_yaw_rate_radps: np.ndarray  # (T,)
    ego_extent_m: np.ndarray  # (2,) length, width
    agents_xy_m: tuple[np.ndarray, ...]
    agents_yaw_rad: tuple[np.ndarray, ...]
    agents_extent_m: tuple[np.ndarray, ...]
    agents_velocity_mps: tuple[np.ndarray, ...]
    agents_track_id: tuple[np.ndarray, ...]
    agents_class: tuple[np.ndarray, ...]  # AGENT_CLASSES indices
    collisions: tuple[tuple[int, int, CollisionType], ...]
    road_map: RoadMap
    traffic_lights: bool = False  # whether the world has any (none yet: red-light terms not measured)
    # the agents end to end as the recorder holds them; None: concatenated from the per-step arrays on first use
    agents_end_to_end: AgentRows | None = field(default=None, repr=False, compare=False)

    @cached_property
    def agent_rows(self) -> AgentRows:
        if self.agents_end_to_end is not None:
            return self.agents_end_to_end
        counts = np.fromiter(map(len, self.agents_xy_m), dtype=np.intp, count=self.steps)
        return AgentRows(
            step=np.repeat(np.arange(self.steps), counts),
            xy_m=np.concatenate([np.zeros((0, 2)), *self.agents_xy_m]),
            yaw_rad=np.concatenate([np.zeros(0), *self.agents_yaw_rad]),
            extent_m=np.concatenate([np.zeros((0, 2)), *self.agents_extent_m]),
            velocity_mps=np.concatenate([np.zeros((0, 2)), *self.agents_velocity_mps]),
            track_id=np.concatenate([np.zeros(0, dtype=np.int64), *self.agents_track_id]),
        )

    @property
    def steps(self) -> int:
        return len(self.sim_time_s)

    @cached_property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.sim_time_s))) if self.steps > 1 else 0.1

    @property
    def duration_s(self) -> float:
        return self.steps * self.dt_s


# read from a model's __dict__, where pydantic keeps its fields' values (faster than attribute access)
_EGO_ROW = itemgetter("x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps", "yaw_rate_radps")
_AGENT_ROW = itemgetter("x_m", "y_m", "yaw_rad", "length_m", "width_m", "vx_mps", "vy_mps", "track_id")
_AGENT_LABEL = itemgetter("label")


@dataclass
class TraceRecorder:
    """Collects an episode's observations into an ``EpisodeTrace`` (only the fields the metrics read). Each step
    appends its numbers to flat lists (no numpy per step); ``trace`` makes the arrays once."""

    _times: list[float] = field(default_factory=list)
    _ego: list[float] = field(default_factory=list)  # 6 a step (_EGO_ROW)
    _counts: list[int] = field(default_factory=list)
    _agents: list[float] = field(default_factory=list)  # 8 an agent (_AGENT_ROW)
    _labels: list[str] = field(default_factory=list)
    _collisions: list[tuple[int, int, CollisionType]] = field(default_factory=list)
    _extent: tuple[float, float] = (4.5, 1.9)

    def add(self, observation: Observation) -> None:
        fields = list(map(vars, observation.agents))
        self._add(observation, len(fields), chain.from_iterable(map(_AGENT_ROW, fields)), map(_AGENT_LABEL, fields))

    def add_rows(self, observation: Observation, agent_rows: np.ndarray, labels: Sequence[str]) -> None:
        """``add`` for an observation whose agents come as rows instead (a world pool's, made from its arrays
        without an object per agent; ``observation.agents`` is not read): ``agent_rows`` (N, 8) x_m, y_m, yaw_rad,
        length_m, width_m, vx_mps, vy_mps, track_id, and their labels (model.scene.AGENT_CLASSES names)."""
        self._add(observation, len(labels), agent_rows.ravel().tolist(), labels)

    def _add(self, observation: Observation, count: int, rows: Iterable[float], labels: Iterable[str]) -> None:
        ego, step = observation.ego, len(self._times)
        self._times.append(observation.sim_time_s)
        self._ego.extend(_EGO_ROW(vars(ego)))
        self._extent = (ego.length_m, ego.width_m)
        self._counts.append(count)
        self._agents.extend(rows)
        self._labels.extend(labels)
        for event in observation.collisions:
            self._collisions.append((step, event.track_id, CollisionType(event.type)))

    def trace(self, road_map: RoadMap) -> EpisodeTrace:
        ego = np.array(self._ego, dtype=np.float64).reshape(-1, 6)
        agents = np.array(self._agents, dtype=np.float64).reshape(-1, 8)
        labels = np.fromiter(map(_CLASS_INDEX.__getitem__, self._labels), dtype=np.int64, count=len(self._labels))
        track = agents[:, 7].astype(np.int64)
        counts = np.array(self._counts, dtype=np.intp)
        ends = np.cumsum(counts).tolist()
        steps = [slice(end - count, end) for end, count in zip(ends, self._counts, strict=True)]
        rows = AgentRows(
            step=np.repeat(np.arange(len(counts)), counts),
            xy_m=agents[:, 0:2],
            yaw_rad=agents[:, 2],
            extent_m=agents[:, 3:5],
            velocity_mps=agents[:, 5:7],
            track_id=track,
        )
        return EpisodeTrace(
            sim_time_s=np.array(self._times, dtype=np.float64),
            ego_xy_m=ego[:, 0:2],
            ego_yaw_rad=ego[:, 2],
            ego_velocity_mps=ego[:, 3:5],
            ego_yaw_rate_radps=ego[:, 5],
            ego_extent_m=np.array(self._extent),
            agents_xy_m=tuple(agents[k, 0:2] for k in steps),
            agents_yaw_rad=tuple(agents[k, 2] for k in steps),
            agents_extent_m=tuple(agents[k, 3:5] for k in steps),
            agents_velocity_mps=tuple(agents[k, 5:7] for k in steps),
            agents_track_id=tuple(track[k] for k in steps),
            agents_class=tuple(labels[k] for k in steps),
            collisions=tuple(self._collisions),
            road_map=road_map,
            agents_end_to_end=rows,
        )


# ------------------------------------------------------------------------------------------------ map geometry


@dataclass(frozen=True)
class _Lane:
    path: Path
    half_left_m: np.ndarray  # (K,) at the path's vertices
    half_right_m: np.ndarray
    low: np.ndarray  # (2,) bounding box, with the widths
    high: np.ndarray
    speed_limit_mps: float | None


@dataclass(frozen=True)
class LaneGeometry:
    """A map's lanes as paths with their half-widths (from the boundaries), their connections and limits."""

    lanes: tuple[_Lane, ...]
    connected: tuple[frozenset[int], ...]  # per lane: itself, its successors and predecessors (two hops)
    route: Path | None
    route_limits_mps: np.ndarray  # (V,) the speed limit of the route lane each route vertex belongs to

    @cached_property
    def connected_matrix(self) -> np.ndarray:
        """(L + 1, L) ``connected`` as rows of flags, and a last row of none (for lane -1: no lane)."""
        matrix = np.zeros((len(self.lanes) + 1, len(self.lanes)), dtype=bool)
        for k, links in enumerate(self.connected):
            matrix[k, list(links)] = True
        return matrix

    @cached_property
    def bundle(self) -> PathBundle:
        """The lanes' paths end to end (``locate`` projects onto all of them in one pass)."""
        return PathBundle.of(tuple(lane.path for lane in self.lanes))

    @cached_property
    def arrays(self) -> dict[str, np.ndarray]:
        """Per lane: bounding box (``low``, ``high``: (L, 2)) and ``length`` (L,); per bundle vertex: the half-widths
        (``half_left``, ``half_right``)."""
        lanes = self.lanes
        return {
            "low": np.array([lane.low for lane in lanes]).reshape(-1, 2),
            "high": np.array([lane.high for lane in lanes]).reshape(-1, 2),
            "length": np.array([lane.path.length_m for lane in lanes]),
            "half_left": np.concatenate([np.zeros(0), *(lane.half_left_m for lane in lanes)]),
            "half_right": np.concatenate([np.zeros(0), *(lane.half_right_m for lane in lanes)]),
        }

    @cached_property
    def route_lists(self) -> tuple[list[float], list[float]]:
        """The route's arc lengths and vertex limits as Python floats (the reference's loop reads them one by one)."""
        return ([] if self.route is None else self.route.s.tolist()), self.route_limits_mps.tolist()

    @staticmethod
    def of(road_map: RoadMap) -> "LaneGeometry":
        from scipy.spatial import cKDTree

        lanes = []
        for k, centre in enumerate(road_map.centerlines):
            path = make_path(centre)
            halves = []
            for boundaries in (road_map.left_boundaries, road_map.right_boundaries):
                if k < len(boundaries) and len(boundaries[k]) >= 2:
                    halves.append(cKDTree(np.asarray(boundaries[k], dtype=np.float64)).query(path.points)[0])
                else:
                    halves.append(np.full(len(path.points), 1.75))
            reach = float(max(halves[0].max(), halves[1].max()))
            limit = road_map.speed_limits_mps[k] if k < len(road_map.speed_limits_mps) else None
            lanes.append(
                _Lane(path, halves[0], halves[1], path.points.min(0) - reach, path.points.max(0) + reach, limit)
            )
        index = {lane_id: k for k, lane_id in enumerate(road_map.lane_ids)}
        forward: list[set[int]] = [set() for _ in lanes]
        for k, successors in enumerate(road_map.successors):
            for lane_id in successors:
                if lane_id in index:
                    forward[k].add(index[lane_id])
        links: list[set[int]] = [{k} | forward[k] for k in range(len(lanes))]
        for k in range(len(lanes)):
            for j in forward[k]:
                links[j].add(k)
        connected = tuple(frozenset(links[k] | {m for j in links[k] for m in links[j]}) for k in range(len(lanes)))
        route_lanes = [index[lane_id] for lane_id in road_map.route if lane_id in index]
        route, route_limits = None, np.zeros(0)
        if route_lanes:
            route = concatenate([lanes[k].path for k in route_lanes])
            known = [lane.speed_limit_mps for lane in lanes if lane.speed_limit_mps]
            default = min(known) if known else 13.9
            points = np.concatenate([lanes[k].path.points for k in route_lanes])
            limits = np.concatenate(
                [np.full(len(lanes[k].path.points), lanes[k].speed_limit_mps or default) for k in route_lanes]
            )
            keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])  # as make_path
            route_limits = limits[keep]
        return LaneGeometry(tuple(lanes), connected, route, route_limits)

    def locate(self, points_xy_m: np.ndarray, slack_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """For (P, 2) points: (P, L) whether each lies in each lane (widened by ``slack_m``), and (P, L) the lane's
        direction there (rad; NaN where outside)."""
        inside, heading = self.locate_widened(points_xy_m, (slack_m,))
        return inside[0], heading

    def locate_widened(self, points_xy_m: np.ndarray, slacks_m: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """``locate`` for several slacks at once: (S, P, L) whether each point lies in each lane widened by each of
        ``slacks_m``, and (P, L) the lane's direction there (NaN where outside the lane widened by the first slack).
        Each point is projected once onto each lane whose bounding box (widened by the widest slack) holds it, all
        (point, lane) pairs in one pass (``PathBundle``: to the bit what ``project`` gives on the lane's path)."""
        points = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
        slacks = [float(x) for x in slacks_m]
        inside = np.zeros((len(slacks), len(points), len(self.lanes)), dtype=bool)
        heading = np.full(inside.shape[1:], np.nan)
        a, widest = self.arrays, max(slacks)
        low, high = a["low"], a["high"]
        x, y = points[:, :1], points[:, 1:]
        box = (x >= low[:, 0] - widest) & (x <= high[:, 0] + widest) & (y >= low[:, 1] - widest)
        point, lane = np.nonzero(box & (y <= high[:, 1] + widest))  # (M,) pairs
        if not len(point):
            return inside, heading
        bundle, xy = self.bundle, points[point]
        start, last = bundle.point_start[lane], bundle.last_segment[lane]
        _, nearest = bundle.tree.query(np.column_stack([xy, _PATH_SEPARATION_M * lane]))
        segments = np.stack([np.maximum(nearest - start - 1, 0), np.minimum(nearest - start, last)], axis=1)
        s, d = _project(bundle.points, bundle.s, segments, segments + start[:, None], last[:, None], xy)
        # the vertex each lane's own np.searchsorted(path.s, s) gives (as PathBundle finds segments), clipped to it
        counted = np.searchsorted(bundle.path_and_s, _complex(lane, s)) - start
        vertex = start + np.minimum(np.maximum(counted, 0), last + 1)
        along = (s >= -1e-6) & (s <= a["length"][lane] + 1e-6)
        half_left, half_right = a["half_left"][vertex], a["half_right"][vertex]
        px, py = xy[:, 0], xy[:, 1]
        for j, slack in enumerate(slacks):
            within = (px >= low[lane, 0] - slack) & (px <= high[lane, 0] + slack) & along
            within &= (py >= low[lane, 1] - slack) & (py <= high[lane, 1] + slack)
            within &= (d <= half_left + slack) & (-d <= half_right + slack)
            inside[j, point[within], lane[within]] = True
            if j == 0:
                heading[point[within], lane[within]] = bundle.yaw_at(lane[within], s[within])
        return inside, heading


_GEOMETRY: MapCache[LaneGeometry] = MapCache()


def lane_geometry(road_map: RoadMap) -> LaneGeometry:
    return _GEOMETRY.get(road_map, lambda: LaneGeometry.of(road_map))


def _box_corners(xy: np.ndarray, yaw: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """(..., 4, 2) corners of boxes (..., 2) centre, (...) yaw, (..., 2) length/width."""
    half = 0.5 * np.asarray(extent)
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    local = signs * half[..., None, :]
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y], axis=-1) + np.asarray(xy)[..., None, :]


def _overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test of boxes (N, 4, 2) against (N, 4, 2): (N,) whether they overlap. The four axes (each
    box's two edge normals) at once, corners and axes first (numpy reduces over a short last axis slowly); each
    projection is x * axis_x + y * axis_y."""
    ax, ay = np.ascontiguousarray(a.transpose(2, 1, 0))  # (4 corners, N) each
    bx, by = np.ascontiguousarray(b.transpose(2, 1, 0))
    normal_y = np.concatenate([ax[1:3] - ax[0:2], bx[1:3] - bx[0:2]])  # (4 axes, N): the edges' x ...
    normal_x = -np.concatenate([ay[1:3] - ay[0:2], by[1:3] - by[0:2]])  # ... and minus their y
    pa = ax[:, None] * normal_x + ay[:, None] * normal_y  # (4 corners, 4 axes, N)
    pb = bx[:, None] * normal_x + by[:, None] * normal_y
    return np.all((pa.max(0) > pb.min(0)) & (pb.max(0) > pa.min(0)), axis=0)


# ------------------------------------------------------------------------------------------ the shared context


class TraceContext:
    """A trace with the geometry its metrics share, each computed once on first use."""

    def __init__(self, trace: EpisodeTrace) -> None:
        self.trace = trace
        self.geometry = lane_geometry(trace.road_map)

    @property
    def has_lanes(self) -> bool:
        return bool(self.geometry.lanes)

    @cached_property
    def corners(self) -> np.ndarray:
        t = self.trace
        return _box_corners(t.ego_xy_m, t.ego_yaw_rad, np.broadcast_to(t.ego_extent_m, (t.steps, 2)))  # (T, 4, 2)

    @cached_property
    def speed_mps(self) -> np.ndarray:
        return np.hypot(self.trace.ego_velocity_mps[:, 0], self.trace.ego_velocity_mps[:, 1])

    @cached_property
    def _lanes(self) -> tuple[np.ndarray, np.ndarray]:
        """The ego's centre (T rows) and then its corners (4 T rows) against every lane: (2, 5 T, L) inside, as
        is and widened by the drivable-area tolerance, and (5 T, L) the lane's direction (``locate_widened``)."""
        points = np.concatenate([self.trace.ego_xy_m, self.corners.reshape(-1, 2)])
        return self.geometry.locate_widened(points, (0.0, DRIVABLE_AREA_TOLERANCE_M))

    @cached_property
    def centre_lanes(self) -> tuple[np.ndarray, np.ndarray]:
        inside, heading = self._lanes
        steps = self.trace.steps
        return inside[0, :steps], heading[:steps]

    @cached_property
    def aligned(self) -> np.ndarray:
        """(T, L): lanes that hold the ego's centre and run within 90 degrees of its heading."""
        inside, heading = self.centre_lanes
        return inside & (np.abs(wrap_angle(np.nan_to_num(heading) - self.trace.ego_yaw_rad[:, None])) < 0.5 * np.pi)

    @cached_property
    def ego_lane(self) -> np.ndarray:
        """(T,) the ego's lane (the first aligned lane holding its centre), -1 where none."""
        aligned = self.aligned
        return np.where(aligned.any(1), np.argmax(aligned, axis=1), -1)

    @cached_property
    def off_road(self) -> np.ndarray:
        """(T,) some corner more than the tolerance outside every lane."""
        inside = self._lanes[0][1, self.trace.steps :]
        corner_on_road: np.ndarray = inside.any(axis=1).reshape(-1, 4)
        return ~np.all(corner_on_road, axis=1)

    @cached_property
    def across_lanes(self) -> np.ndarray:
        """(T,) the ego's footprint is not within its own lane (with the lanes it continues into)."""
        inside = self._lanes[0][0, self.trace.steps :].reshape(self.trace.steps, 4, -1)
        own = self.geometry.connected_matrix[self.ego_lane]  # lane -1: the matrix's last row, no lane
        corner_in_own: np.ndarray = np.any(inside & own[:, None, :], axis=2)
        return (self.ego_lane < 0) | ~np.all(corner_in_own, axis=1)

    @cached_property
    def route_progress(self) -> tuple[float, float] | None:
        """(progress m, reference m) along the route, or None without a route."""
        route = self.geometry.route
        if route is None:
            return None
        s, _ = project(route, self.trace.ego_xy_m)
        start = float(s[0])
        progress = float(np.max(s) - start)
        # the reference: driving the route at its lanes' limits from the start, for the episode's time, to its end
        route_s, limits = self.geometry.route_lists  # Python floats: the same arithmetic, without numpy per vertex
        length, last = route.length_m, len(route_s) - 1
        reference, position, remaining = 0.0, start, self.trace.duration_s
        while remaining > 1e-9 and position < length - 1e-9:
            vertex = min(bisect_right(route_s, position), last)  # np.searchsorted(route.s, position, "right")
            limit = limits[vertex - 1 if vertex > 0 else 0]
            step = min(remaining, max((route_s[vertex] - position) / limit, 1e-3))
            advance = min(limit * step, length - position)
            position, reference, remaining = position + advance, reference + advance, remaining - step
        return progress, reference


# ------------------------------------------------------------------------------------------------ the metrics

Terms = dict[str, float | None]


class DrivingMetric(ABC):
    """One metric: its terms from a trace's context; None for a term it cannot measure (``not_measured``)."""

    name: ClassVar[str]

    @abstractmethod
    def compute(self, context: TraceContext) -> Terms: ...

    def not_measured(self, context: TraceContext) -> dict[str, str]:
        """Term -> why it is not measured in this trace's world."""
        return {}


METRICS: dict[str, type[DrivingMetric]] = {}


def register(metric: type[DrivingMetric]) -> type[DrivingMetric]:
    METRICS[metric.name] = metric
    return metric


def metric_factory(name: str) -> DrivingMetric:
    try:
        return METRICS[name]()
    except KeyError:
        raise ValueError(f"unknown driving metric {name!r}; known: {', '.join(METRICS)}") from None


@register
class RouteProgress(DrivingMetric):
    name = "route"

    def compute(self, context: TraceContext) -> Terms:
        measured = context.route_progress
        if measured is None:
            return {"route_progress_m": None, "route_reference_m": None, "route_completion": None}
        progress, reference = measured
        completion = 1.0 if reference <= 0 else float(np.clip(progress / reference, 0.0, 1.0))
        return {"route_progress_m": progress, "route_reference_m": reference, "route_completion": completion}

    def not_measured(self, context: TraceContext) -> dict[str, str]:
        if context.geometry.route is None:
            return dict.fromkeys(("route_progress_m", "route_reference_m", "route_completion"), NO_ROUTE)
        return {}


@register
class LaneCompliance(DrivingMetric):
    """Off the drivable area, across lanes without a lane change, against the lane's direction."""

    name = "lanes"
    terms = ("off_road_s", "off_road_distance_m", "off_lane_s", "wrong_way_s", "wrong_way_max_1s_m")

    def compute(self, context: TraceContext) -> Terms:
        if not context.has_lanes:
            return dict.fromkeys(self.terms)
        t, dt = context.trace, context.trace.dt_s
        off_road = context.off_road
        step_m = np.concatenate([np.linalg.norm(np.diff(t.ego_xy_m, axis=0), axis=1), [0.0]])
        return {
            "off_road_s": float(off_road.sum() * dt),
            "off_road_distance_m": float(step_m[off_road].sum()),
            "off_lane_s": float(self._unexplained(context) * dt),
            **self._wrong_way(context),
        }

    def not_measured(self, context: TraceContext) -> dict[str, str]:
        return {} if context.has_lanes else dict.fromkeys(self.terms, NO_LANES)

    @staticmethod
    def _unexplained(context: TraceContext) -> int:
        """Steps across lanes, less the stretches that end in another lane (not one the ego's lane continues
        into) within LANE_CHANGE_MAX_S: those are lane changes."""
        across, lane = context.across_lanes.tolist(), context.ego_lane.tolist()
        connected = context.geometry.connected
        limit = int(round(LANE_CHANGE_MAX_S / context.trace.dt_s))
        count, t, steps = 0, 0, len(across)
        while t < steps:
            if not across[t]:
                t += 1
                continue
            end = t
            while end < steps and across[end]:
                end += 1
            before = lane[t - 1] if t > 0 else -1
            after = lane[end] if end < steps else -1
            changed = before >= 0 and after >= 0 and after not in connected[before]
            count += max(0, end - t - limit) if changed else end - t
            t = end
        return count

    @staticmethod
    def _wrong_way(context: TraceContext) -> Terms:
        """Seconds with the centre in lanes that all run against the ego's motion, and the most it moved against
        its lane's direction in any 1 s window (nuPlan's driving-direction compliance)."""
        t = context.trace
        inside, heading = context.centre_lanes
        motion = np.diff(t.ego_xy_m, axis=0, append=t.ego_xy_m[-1:])
        # the motion along the lane holding the centre that runs nearest the ego's heading (its own lane)
        along = np.cos(np.nan_to_num(heading)) * motion[:, :1] + np.sin(np.nan_to_num(heading)) * motion[:, 1:]
        along = np.where(inside, along, -np.inf).max(1)
        along = np.where(inside.any(1), along, 0.0)
        against = np.maximum(-along, 0.0)
        wrong = inside.any(1) & ~context.aligned.any(1) & (context.speed_mps > STOPPED_SPEED_MPS)
        window = max(1, int(round(DIRECTION_WINDOW_S / t.dt_s)))
        sums = np.convolve(against, np.ones(window), mode="valid") if len(against) >= window else [against.sum()]
        return {"wrong_way_s": float(wrong.sum() * t.dt_s), "wrong_way_max_1s_m": float(np.max(sums))}


@register
class SpeedLimit(DrivingMetric):
    name = "speed_limit"
    terms = ("speeding_s", "speed_excess_mean_mps", "speed_excess_max_mps", "speed_limit_score")

    def compute(self, context: TraceContext) -> Terms:
        lanes = context.geometry.lanes
        if not lanes or all(lane.speed_limit_mps is None for lane in lanes):
            return dict.fromkeys(self.terms)
        t, dt = context.trace, context.trace.dt_s
        limits = np.array([lane.speed_limit_mps or np.inf for lane in lanes])
        limit = np.where(context.aligned, limits, np.inf).min(1)  # the ego's lane's; none off every lane
        excess = np.where(np.isfinite(limit), np.maximum(context.speed_mps - limit, 0.0), 0.0)
        speeding = excess > SPEEDING_TOLERANCE_MPS
        excess = np.where(speeding, excess, 0.0)
        integral = float(excess.sum() * dt)
        return {
            "speeding_s": float(speeding.sum() * dt),
            "speed_excess_mean_mps": float(excess[speeding].mean()) if speeding.any() else 0.0,
            "speed_excess_max_mps": float(excess.max(initial=0.0)),
            "speed_limit_score": max(0.0, 1.0 - integral / (MAX_OVERSPEED_MPS * t.duration_s)),
        }

    def not_measured(self, context: TraceContext) -> dict[str, str]:
        lanes = context.geometry.lanes
        if not lanes or all(lane.speed_limit_mps is None for lane in lanes):
            return dict.fromkeys(self.terms, "not measured (the map's lanes have no speed limits)")
        return {}


@register
class TrafficRules(DrivingMetric):
    """Red lights, stop lines, pedestrians at crossings: measured where the world has them (none yet)."""

    name = "rules"
    terms = ("red_lights_run", "stop_line_violations", "pedestrian_yield_failures")

    def compute(self, context: TraceContext) -> Terms:
        return dict.fromkeys(self.terms)

    def not_measured(self, context: TraceContext) -> dict[str, str]:
        return dict(zip(self.terms, (NO_TRAFFIC_LIGHTS, NO_STOP_LINES, NO_CROSSINGS), strict=True))


@register
class Comfort(DrivingMetric):
    """nuPlan's ego_is_comfortable: each quantity's extreme over the episode against its bound, the fraction of
    steps with every quantity within bounds, and whether all steps are (``comfortable``, 1 or 0)."""

    name = "comfort"
    terms = (*COMFORT_LIMITS, "comfort_within_fraction", "comfortable")

    def compute(self, context: TraceContext) -> Terms:
        t = context.trace
        if t.steps < 3:
            return dict.fromkeys(self.terms)
        values = self.series(t)
        within = values["min_lon_accel_mps2"] >= COMFORT_LIMITS["min_lon_accel_mps2"]
        for key, bound in COMFORT_LIMITS.items():
            if key != "min_lon_accel_mps2":
                within &= values[key] <= bound
        return {
            "min_lon_accel_mps2": float(values["min_lon_accel_mps2"].min()),
            **{key: float(values[key].max()) for key in COMFORT_LIMITS if key != "min_lon_accel_mps2"},
            "comfort_within_fraction": float(within.mean()),
            "comfortable": float(within.all()),
        }

    def not_measured(self, context: TraceContext) -> dict[str, str]:
        return dict.fromkeys(self.terms, "not measured (fewer than 3 steps)") if context.trace.steps < 3 else {}

    @staticmethod
    def series(t: EpisodeTrace) -> dict[str, np.ndarray]:
        """Per step: longitudinal acceleration (both bounds read it) and the absolute values of the others."""
        dt = t.dt_s
        window = max(3, int(round(SMOOTHING_WINDOW_S / dt)) | 1)
        window = min(window, t.steps if t.steps % 2 else t.steps - 1)

        def derivative(x: np.ndarray) -> np.ndarray:
            return savgol_filter(x, window, min(2, window - 1), deriv=1, delta=dt, axis=0, mode="interp")

        yaw = np.unwrap(t.ego_yaw_rad)
        first = derivative(np.column_stack([t.ego_velocity_mps, yaw]))  # the filter treats each column alone
        accel, yaw_rate = first[:, 0:2], first[:, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        lon = c * accel[:, 0] + s * accel[:, 1]
        second = derivative(np.column_stack([accel, yaw_rate, lon]))
        jerk, yaw_accel, lon_jerk = second[:, 0:2], second[:, 2], second[:, 3]
        return {
            "min_lon_accel_mps2": lon,
            "max_lon_accel_mps2": lon,
            "max_abs_lat_accel_mps2": np.abs(-s * accel[:, 0] + c * accel[:, 1]),
            "max_abs_yaw_rate_radps": np.abs(yaw_rate),
            "max_abs_yaw_accel_radps2": np.abs(yaw_accel),
            "max_abs_lon_jerk_mps3": np.abs(lon_jerk),
            "max_abs_mag_jerk_mps3": np.hypot(jerk[:, 0], jerk[:, 1]),
        }


@register
class TimeToCollision(DrivingMetric):
    name = "ttc"

    def compute(self, context: TraceContext) -> Terms:
        ttc = self.per_step(context)
        finite = ttc[np.isfinite(ttc)]
        least = float(finite.min()) if len(finite) else None
        return {
            "min_ttc_s": least,
            "ttc_below_bound_s": float((ttc < LEAST_MIN_TTC_S).sum() * context.trace.dt_s),
            "ttc_within_bound": float(least is None or least >= LEAST_MIN_TTC_S),
        }

    @staticmethod
    def per_step(context: TraceContext) -> np.ndarray:
        """(T,) time to collision at each step (inf: none within the horizon, or the ego stopped). All steps'
        agents at once: the pairs whose centres cannot come within reach of each other at constant velocity
        within the horizon are left out before the boxes are tested."""
        t = context.trace
        ttc = np.full(t.steps, np.inf)
        rows = t.agent_rows
        if not len(rows.step):
            return ttc
        step, xy, v, yaw, extent = rows.step, rows.xy_m, rows.velocity_mps, rows.yaw_rad, rows.extent_m
        track = rows.track_id
        hit_at = {tr: at for at, tr, _ in t.collisions}
        first_hit = np.full(len(track), t.steps)
        for tr, at in hit_at.items():
            first_hit[track == tr] = at
        ego_xy, ego_v, ego_yaw = t.ego_xy_m[step], t.ego_velocity_mps[step], t.ego_yaw_rad[step]
        rel, dv = xy - ego_xy, v - ego_v
        across = context.across_lanes[step] if context.has_lanes else np.zeros(len(step), dtype=bool)
        ahead = rel[:, 0] * np.cos(t.ego_yaw_rad)[step] + rel[:, 1] * np.sin(t.ego_yaw_rad)[step] > 0.0
        # the closest the centres come within the horizon, at constant relative velocity (sums of two terms written
        # out: the same numbers as np.sum and np.linalg.norm over the pair's axis)
        dot, dv2 = rel[:, 0] * dv[:, 0] + rel[:, 1] * dv[:, 1], dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]
        closing = np.clip(-dot / np.maximum(dv2, 1e-12), 0.0, TTC_HORIZON_S)
        gap = rel + closing[:, None] * dv
        nearest = np.sqrt(gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1])
        reach = 0.5 * (float(np.hypot(*t.ego_extent_m)) + np.hypot(extent[:, 0], extent[:, 1]))
        keep = (context.speed_mps[step] > STOPPED_SPEED_MPS) & (first_hit > step) & (nearest < reach)
        keep &= ahead | across
        idx = np.flatnonzero(keep)
        if not len(idx):
            return ttc
        times = TTC_STEP_S * np.arange(1, int(round(TTC_HORIZON_S / TTC_STEP_S)) + 1)  # (K,)
        future = times[None, :, None]
        ego_at = ego_xy[idx, None, :] + future * ego_v[idx, None, :]  # (M, K, 2) the centres along the horizon
        agent_at = xy[idx, None, :] + future * v[idx, None, :]
        # two boxes overlap only while their centres are within the sum of their half-diagonals (``reach``; the
        # margin keeps every pair the box test could find): the test runs on those (pair, time) entries alone
        gap = agent_at - ego_at
        pair, when = np.nonzero(np.hypot(gap[..., 0], gap[..., 1]) <= reach[idx, None] + 1e-6)
        ego_future = _box_corners(ego_at[pair, when], ego_yaw[idx[pair]], t.ego_extent_m)
        agent_future = _box_corners(agent_at[pair, when], yaw[idx[pair]], extent[idx[pair]])
        meets = np.zeros((len(idx), len(times)), dtype=bool)  # (M, K)
        meets[pair, when] = _overlap(ego_future, agent_future)
        met = meets.any(1)
        np.minimum.at(ttc, step[idx[met]], times[np.argmax(meets[met], axis=1)])
        return ttc


class CollisionFault(BaseModel):
    """One collision, classified as nuPlan does (see the module docstring)."""

    track_id: int
    step: int
    type: CollisionType
    agent_class: str
    kind: str = Field(description="stopped_ego, stopped_track, active_front, active_rear or active_lateral")
    at_fault: bool


@register
class AtFault(DrivingMetric):
    name = "fault"

    def compute(self, context: TraceContext) -> Terms:
        faults = self.classify(context)
        return {
            "at_fault_collisions": float(sum(f.at_fault for f in faults)),
            "not_at_fault_collisions": float(sum(not f.at_fault for f in faults)),
        }

    @staticmethod
    def classify(context: TraceContext) -> list[CollisionFault]:
        t, result = context.trace, []
        across = context.across_lanes if context.has_lanes else np.zeros(t.steps, dtype=bool)
        off_road = context.off_road if context.has_lanes else np.zeros(t.steps, dtype=bool)
        for step, track, kind in t.collisions:
            rows = np.flatnonzero(t.agents_track_id[step] == track)
            agent_speed = float(np.hypot(*t.agents_velocity_mps[step][rows[0]])) if len(rows) else np.inf
            label = AGENT_CLASSES[int(t.agents_class[step][rows[0]])] if len(rows) else "unknown"
            if context.speed_mps[step] <= STOPPED_SPEED_MPS:
                name, fault = "stopped_ego", False
            elif agent_speed <= STOPPED_SPEED_MPS:
                name, fault = "stopped_track", True
            elif kind == CollisionType.FRONT:
                name, fault = "active_front", True
            elif kind == CollisionType.REAR:
                name, fault = "active_rear", False
            else:
                name, fault = "active_lateral", bool(across[step] or off_road[step])
            result.append(
                CollisionFault(track_id=track, step=step, type=kind, agent_class=label, kind=name, at_fault=fault)
            )
        return result


# ------------------------------------------------------------------------------------------- per-episode terms


class DrivingTerms(BaseModel):
    """Every per-episode term (None: not measured in this world; the reason in ``not_measured``)."""

    duration_s: float = 0.0
    route_progress_m: float | None = None
    route_reference_m: float | None = None
    route_completion: float | None = None
    off_road_s: float | None = None
    off_road_distance_m: float | None = None
    off_lane_s: float | None = None
    wrong_way_s: float | None = None
    wrong_way_max_1s_m: float | None = None
    speeding_s: float | None = None
    speed_excess_mean_mps: float | None = None
    speed_excess_max_mps: float | None = None
    speed_limit_score: float | None = None
    red_lights_run: float | None = None
    stop_line_violations: float | None = None
    pedestrian_yield_failures: float | None = None
    min_lon_accel_mps2: float | None = None
    max_lon_accel_mps2: float | None = None
    max_abs_lat_accel_mps2: float | None = None
    max_abs_yaw_rate_radps: float | None = None
    max_abs_yaw_accel_radps2: float | None = None
    max_abs_lon_jerk_mps3: float | None = None
    max_abs_mag_jerk_mps3: float | None = None
    comfort_within_fraction: float | None = None
    comfortable: float | None = None
    min_ttc_s: float | None = Field(None, description="None: no agent on a collision course within the horizon")
    ttc_below_bound_s: float | None = None
    ttc_within_bound: float | None = None
    at_fault_collisions: float | None = None
    not_at_fault_collisions: float | None = None
    collision_faults: list[CollisionFault] = Field(default_factory=list)
    nuplan_score: float | None = None
    nuplan_multipliers: dict[str, float] = Field(default_factory=dict)
    nuplan_weighted: dict[str, float] = Field(default_factory=dict)
    carla_route_completion: float | None = None
    carla_infraction_penalty: float | None = None
    carla_driving_score: float | None = None
    not_measured: dict[str, str] = Field(default_factory=dict)


def driving_terms(trace: EpisodeTrace, metrics: Sequence[str] = tuple(METRICS)) -> DrivingTerms:
    """Every registered metric's terms of ``trace``, and the composite scores built from them."""
    context = TraceContext(trace)
    terms: Terms = {}
    not_measured: dict[str, str] = {}
    for name in metrics:
        metric = metric_factory(name)
        terms.update(metric.compute(context))
        not_measured.update(metric.not_measured(context))
    faults = AtFault.classify(context)
    result = DrivingTerms(duration_s=trace.duration_s, collision_faults=faults, not_measured=not_measured, **terms)
    return with_scores(result, faults)


def progress_ratio(progress_m: float, reference_m: float) -> float:
    """nuPlan's ego-to-reference progress ratio: 0 below -threshold, else min(1, max(p, th) / max(ref, th))."""
    if progress_m < -SCORE_PROGRESS_THRESHOLD_M:
        return 0.0
    threshold = SCORE_PROGRESS_THRESHOLD_M
    return float(min(1.0, max(progress_m, threshold) / max(reference_m, threshold)))


def with_scores(terms: DrivingTerms, faults: Sequence[CollisionFault] | None = None) -> DrivingTerms:
    """``terms`` with nuPlan's and CARLA's composite scores (None where a term they need is not measured)."""
    faults = terms.collision_faults if faults is None else faults
    update: dict[str, object] = {}
    needed = (terms.route_progress_m, terms.off_road_s, terms.wrong_way_max_1s_m, terms.speed_limit_score)
    if all(v is not None for v in needed) and terms.route_reference_m is not None:
        ratio = progress_ratio(terms.route_progress_m or 0.0, terms.route_reference_m)
        wrong = terms.wrong_way_max_1s_m or 0.0
        multipliers = {
            "no_at_fault_collisions": 0.0 if any(f.at_fault for f in faults) else 1.0,
            "drivable_area": 0.0 if (terms.off_road_s or 0.0) > 0 else 1.0,
            "driving_direction": 1.0
            if wrong <= DIRECTION_COMPLIANT_M
            else 0.5
            if wrong <= DIRECTION_VIOLATION_M
            else 0.0,
            "making_progress": 1.0 if ratio >= MIN_PROGRESS_RATIO else 0.0,
        }
        weighted = {
            "progress": ratio,
            "ttc": terms.ttc_within_bound if terms.ttc_within_bound is not None else 1.0,
            "speed_limit": terms.speed_limit_score or 0.0,
            "comfort": terms.comfortable if terms.comfortable is not None else 1.0,
        }
        average = sum(NUPLAN_WEIGHTS[k] * v for k, v in weighted.items()) / sum(NUPLAN_WEIGHTS.values())
        update.update(
            nuplan_score=float(np.prod(list(multipliers.values())) * average),
            nuplan_multipliers=multipliers,
            nuplan_weighted=weighted,
        )
    if terms.route_completion is not None:
        driven = (terms.route_progress_m or 0.0) + 1e-9
        off_share = min(1.0, (terms.off_road_distance_m or 0.0) / driven) if driven > 1e-6 else 0.0
        completion = terms.route_completion * (1.0 - off_share)
        penalty = 1.0
        for fault in faults:
            penalty *= CARLA_PENALTIES[_carla_group(fault.agent_class)]
        for key, count in (("red_light", terms.red_lights_run), ("stop_sign", terms.stop_line_violations)):
            penalty *= CARLA_PENALTIES[key] ** (count or 0.0)
        update.update(
            carla_route_completion=completion,
            carla_infraction_penalty=penalty,
            carla_driving_score=completion * penalty,
        )
    return terms.model_copy(update=update)


def _carla_group(agent_class: str) -> str:
    """CARLA's collision groups: walkers, vehicles (bicycles are vehicles in CARLA), anything else."""
    return "pedestrian" if agent_class == "pedestrian" else "vehicle" if agent_class in _VEHICLES else "other"
