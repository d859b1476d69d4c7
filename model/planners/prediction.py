"""How the safety layer predicts the other agents over its horizon (world frame; metres, seconds, radians).

Each prediction gives, for N agents at times ``times_s`` (T,), positions (T, N, 2) and yaws (T, N):

- ``constant_velocity``: every agent keeps its world-frame velocity;
- ``along_route``: every agent keeps its speed along and across the ego's route (it follows the road's
  curves where straight-line constant velocity would drift into the next lane, and still shows a cut-in);
- ``lane_following_idm``: every agent on a lane follows that lane (and its first successors) at its offset
  from the centreline, at the speed the intelligent driver model gives it against the nearest agent ahead
  in its lane: the IDM the mock world's traffic drives with (``model.driver_model.idm_acceleration``), so
  a car running up to a queue is predicted to brake, where constant velocity has it drive on. Agents on no
  lane keep constant velocity. The ego is nobody's leader here: the prediction does not count on others
  yielding to the ego.
"""

from dataclasses import dataclass

import numpy as np

from model.driver_model import DriverParams, box_half_extents, idm_acceleration
from model.planners.expert import route_frame, to_route_frame
from model.polyline import Path, concatenate, make_path, pose_at, project
from model.scene import MapCache, RoadMap, SceneFrame, wrap_angle

# DriverParams' IDM defaults, the middle of the ranges the mock world draws its drivers from (world/scenarios.py);
# the desired speed is set per agent: the larger of its lane's limit and its speed now.
PREDICTED_DRIVER = DriverParams(desired_speed_mps=0.0)
LANE_CAPTURE_M = 2.5  # an agent farther than this from every centreline is on no lane
LANE_HEADING_TOLERANCE_RAD = np.pi / 4  # ... or heading more than this off the lane's direction
LANE_MATCH_MARGIN_M = 0.3  # sideways slack, beyond touching, for two agents to count as in one lane
LANE_LOOKAHEAD_M = 200.0  # lanes are chained through first successors up to this far ahead of the agent
LEADER_SEARCH_RADIUS_M = 150.0  # agents farther apart are never each other's leader


@dataclass(frozen=True)
class Prediction:
    xy_m: np.ndarray  # (T, N, 2)
    yaw_rad: np.ndarray  # (T, N)


def constant_velocity(scene: SceneFrame, times_s: np.ndarray) -> Prediction:
    xy = scene.agents_xy_m[None] + times_s[:, None, None] * scene.agents_velocity_mps[None]
    return Prediction(xy, np.broadcast_to(scene.agents_yaw_rad, (len(times_s), len(scene.agents_yaw_rad))))


def along_route(scene: SceneFrame, road_map: RoadMap, times_s: np.ndarray) -> Prediction:
    """Constant velocity in the curvilinear frame of the ego's route (model.planners.expert's)."""
    route = _lanes(road_map).named_route or route_frame(road_map, scene.ego_xy_m).path
    frenet = to_route_frame(route, scene)
    s = frenet.s_m[None] + times_s[:, None] * frenet.s_rate_mps[None]
    d = frenet.d_m[None] + times_s[:, None] * frenet.d_rate_mps[None]
    positions, path_yaw = pose_at(route, s.ravel(), d.ravel())
    heading_offset = scene.agents_yaw_rad - pose_at(route, frenet.s_m)[1]
    return Prediction(positions.reshape(len(times_s), -1, 2), path_yaw.reshape(len(times_s), -1) + heading_offset[None])


class _Lanes:
    """A map's lanes as paths, every centreline segment in one nearest-vertex index, and lane chains (lazily)."""

    def __init__(self, road_map: RoadMap) -> None:
        from scipy.spatial import cKDTree

        # The map's parts, not the map: a MapCache entry must not keep its own key alive.
        self.lane_ids, self.successors = road_map.lane_ids, road_map.successors
        self.paths = [make_path(c) for c in road_map.centerlines]
        # The expert's route (model.planners.expert.route_frame), kept when the map names it (else it depends
        # on where the ego is).
        self.named_route = route_frame(road_map, np.zeros(2)).path if road_map.route else None
        # Per vertex: the segment that starts there (the last vertex of a lane: the one that ends there).
        starts, ends, lane = [], [], []
        for k, path in enumerate(self.paths):
            first = np.minimum(np.arange(len(path.points)), len(path.points) - 2)
            starts.append(path.points[first])
            ends.append(path.points[first + 1])
            lane.append(np.full(len(path.points), k))
        self.segment_start, self.segment_end = np.concatenate(starts), np.concatenate(ends)
        self.vertex_lane = np.concatenate(lane)
        self.tree = cKDTree(np.concatenate([p.points for p in self.paths]))
        self._chains: dict[int, Path] = {}

    def lanes_of(self, xy_m: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
        """(N,) the lane each agent is in (-1: none): the nearest centreline segment among those near its
        position, within LANE_CAPTURE_M sideways and LANE_HEADING_TOLERANCE_RAD of its heading."""
        _, vertices = self.tree.query(xy_m, k=min(16, len(self.vertex_lane)))
        vertices = vertices.reshape(len(xy_m), -1)
        a, b = self.segment_start[vertices], self.segment_end[vertices]  # (N, K, 2)
        seg, rel = b - a, xy_m[:, None] - a
        length2 = np.maximum(np.sum(seg * seg, -1), 1e-12)
        t = np.clip(np.sum(rel * seg, -1) / length2, 0.0, 1.0)
        distance = np.linalg.norm(rel - t[..., None] * seg, axis=-1)
        heading = np.arctan2(seg[..., 1], seg[..., 0])
        aligned = np.abs(wrap_angle(yaw_rad[:, None] - heading)) < LANE_HEADING_TOLERANCE_RAD
        distance = np.where(aligned & (distance < LANE_CAPTURE_M), distance, np.inf)
        best = np.argmin(distance, axis=1)
        rows = np.arange(len(xy_m))
        return np.where(np.isfinite(distance[rows, best]), self.vertex_lane[vertices[rows, best]], -1)

    def chain(self, lane: int) -> Path:
        """The lane followed through first successors for LANE_LOOKAHEAD_M beyond its length (or to a dead end)."""
        if lane not in self._chains:
            ids, lanes, length = self.lane_ids, [lane], self.paths[lane].length_m
            while length < self.paths[lane].length_m + LANE_LOOKAHEAD_M and self.successors[lanes[-1]]:
                successor = self.successors[lanes[-1]][0]
                if successor not in ids or ids.index(successor) in lanes:
                    break
                lanes.append(ids.index(successor))
                length += self.paths[lanes[-1]].length_m
            self._chains[lane] = concatenate([self.paths[k] for k in lanes])
        return self._chains[lane]


_LANES: MapCache[_Lanes] = MapCache()  # each map's lanes, while the map lives


def _lanes(road_map: RoadMap) -> _Lanes:
    return _LANES.get(road_map, lambda: _Lanes(road_map))


def lane_following_idm(
    scene: SceneFrame, road_map: RoadMap, times_s: np.ndarray, driver: DriverParams = PREDICTED_DRIVER
) -> Prediction:
    """IDM along each agent's lane (see the module docstring); ``times_s`` evenly spaced from their step.

    Who is in whose lane is decided once, at t = 0, in each lane agent's own lane coordinates; then the
    simulation is one-dimensional: a lane agent moves by its arc length, an agent on no lane at its
    constant speed along the other's lane."""
    n, dt = len(scene.agents_xy_m), float(times_s[0])
    free = constant_velocity(scene, times_s)
    if not road_map.lane_ids or n == 0:
        return free
    lanes = _lanes(road_map)
    assigned = lanes.lanes_of(scene.agents_xy_m, scene.agents_yaw_rad)
    on_lane = assigned >= 0
    if not on_lane.any():
        return free
    paths = {int(lane): lanes.chain(int(lane)) for lane in np.unique(assigned[on_lane])}
    view = _lane_view(scene, paths, assigned)
    s, speed = view.s_m.copy(), view.speed_mps.copy()
    desired = np.maximum(np.where(on_lane, np.array(road_map.speed_limits_mps)[assigned], 0.0), speed)
    s_history = np.zeros((len(times_s), n))
    rows = np.arange(n)
    for k in range(len(times_s)):
        t = k * dt
        # Where everyone is along each lane agent's lane (rows: that agent; columns: everyone); the speed along
        # it of each row's leader only.
        along = np.where(on_lane[None], s[None] + view.offset_m, view.along_m + view.speed_along_mps * t)
        gaps = np.where(view.in_lane & (along > s[:, None]), along - s[:, None] - view.reach_m, np.inf)
        leader = np.argmin(gaps, axis=1)
        leader_speed = np.where(
            on_lane[leader], speed[leader] * view.heading_cos[rows, leader], view.speed_along_mps[rows, leader]
        )
        accel = idm_acceleration(speed, desired, gaps[rows, leader], speed - leader_speed, driver)
        # np.clip's Python wrapper costs more than the arithmetic on ~20 agents; maximum then minimum is the same
        limited = np.minimum(np.maximum(accel, -driver.max_decel_mps2), driver.max_accel_mps2)
        new_speed = np.maximum(0.0, speed + limited * dt)
        s, speed = s + 0.5 * (speed + new_speed) * dt, new_speed
        s_history[k] = s
    xy, yaw = free.xy_m.copy(), np.array(free.yaw_rad, dtype=np.float64)
    for lane, path in paths.items():
        rows = np.flatnonzero(assigned == lane)
        positions, path_yaw = pose_at(path, s_history[:, rows].ravel(), np.tile(view.d_m[rows], len(times_s)))
        xy[:, rows] = positions.reshape(len(times_s), len(rows), 2)
        yaw[:, rows] = path_yaw.reshape(len(times_s), len(rows))
    return Prediction(xy, yaw)


@dataclass(frozen=True)
class _LaneView:
    """At t = 0, per lane agent i (rows) and every agent j (columns), in i's lane coordinates: j's arc length
    ``along_m`` and its speed along the lane; ``offset_m`` = j's arc length on i's lane minus its own (a lane
    agent j keeps it while it follows a lane that i's continues); ``in_lane`` whether j is ahead-able in i's
    lane; ``reach_m`` half i's length plus half j's extent along the lane; ``heading_cos`` j's heading against
    i's lane. Per agent: ``s_m``, ``d_m``, ``speed_mps`` on its own lane (zeros for agents on no lane)."""

    along_m: np.ndarray
    speed_along_mps: np.ndarray
    offset_m: np.ndarray
    in_lane: np.ndarray
    reach_m: np.ndarray
    heading_cos: np.ndarray
    s_m: np.ndarray
    d_m: np.ndarray
    speed_mps: np.ndarray


def _lane_view(scene: SceneFrame, paths: dict[int, Path], assigned: np.ndarray) -> _LaneView:
    n = len(assigned)
    along, across, cos, half_along, half_across = (np.zeros((n, n)) for _ in range(5))
    unit = np.zeros((n, n, 2))  # the direction of row i's lane where agent j is on it (zeros: rows on no lane)
    for lane, path in paths.items():
        rows = assigned == lane
        a, c = project(path, scene.agents_xy_m)
        path_yaw = pose_at(path, a)[1]
        ha, hc = box_half_extents(scene.agents_yaw_rad - path_yaw, scene.agents_extent_m)
        along[rows], across[rows], half_along[rows], half_across[rows] = a, c, ha, hc
        cos[rows] = np.cos(scene.agents_yaw_rad - path_yaw)
        unit[rows] = np.stack([np.cos(path_yaw), np.sin(path_yaw)], axis=-1)
    own = np.arange(n)
    s, d = along[own, own], across[own, own]
    speed_along = np.einsum("ijk,jk->ij", unit, scene.agents_velocity_mps)
    speed = np.maximum(0.0, speed_along[own, own])
    on_lane = assigned >= 0
    distance = np.linalg.norm(scene.agents_xy_m[:, None] - scene.agents_xy_m[None], axis=-1)
    width = scene.agents_extent_m[:, 1]
    in_lane = (
        on_lane[:, None]
        & (np.abs(across - d[:, None]) < 0.5 * width[:, None] + half_across + LANE_MATCH_MARGIN_M)
        & (distance < LEADER_SEARCH_RADIUS_M)
    )
    in_lane[own, own] = False
    return _LaneView(
        along_m=along,
        speed_along_mps=speed_along,
        offset_m=along - s[None],
        in_lane=in_lane,
        reach_m=0.5 * scene.agents_extent_m[:, 0][:, None] + half_along,
        heading_cos=cos,
        s_m=np.where(on_lane, s, 0.0),
        d_m=np.where(on_lane, d, 0.0),
        speed_mps=np.where(on_lane, speed, 0.0),
    )
