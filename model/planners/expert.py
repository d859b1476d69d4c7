"""The rule-based expert on privileged state: lane following along the route, IDM gap keeping to
whatever will be in its lane (leaders, cut-ins, crossing traffic it yields to), and an escape from
a fast follower (speed up to the limit). It drives the mock world and generates BCSSN's training data.

Prediction: every agent keeps its velocity in the route's curvilinear frame (its speed along and
across the route's centreline), which follows the road's curves where plain constant velocity in x, y
would drift into the next lane, and still shows a car cutting in or crossing.
"""

from dataclasses import dataclass, field

import numpy as np

from model.driver_model import DriverParams, box_half_extents, idm_acceleration
from model.planners.base import TRAJECTORY_DT_S, TRAJECTORY_STEPS, PlanningInput
from model.polyline import Path, concatenate, make_path, pose_at, project
from model.scene import MapCache, RoadMap, SceneFrame, world_to_ego, wrap_angle

_TIMES_S = TRAJECTORY_DT_S * np.arange(1, TRAJECTORY_STEPS + 1)


@dataclass(frozen=True)
class ExpertConfig:
    """Driving style and prediction; units m, s, m/s^2."""

    idm: DriverParams = field(
        default_factory=lambda: DriverParams(
            desired_speed_mps=0.0,  # replaced by the lane's speed limit
            max_accel_mps2=1.5,
            comfort_decel_mps2=2.0,
            time_headway_s=1.5,
            min_gap_m=3.0,
            max_decel_mps2=8.0,
        )
    )
    prediction_horizon_s: float = 5.0
    prediction_step_s: float = 0.1
    corridor_margin_m: float = 0.5  # sideways clearance the expert wants beyond touching
    pass_margin_m: float = 3.0  # an agent entering the lane is ignored if the ego's rear is this far past it by then
    escape_ttc_s: float = 10.0  # a faster car behind closer than this in time -> speed up to the limit
    escape_accel_mps2: float = 3.0
    recovery_time_s: float = 2.0  # a lateral offset from the centreline is closed over this time


@dataclass(frozen=True)
class RouteFrame:
    """The route's centreline as one path, and the speed limit along it (lane start arc lengths, m; m/s)."""

    path: Path
    lane_start_s_m: np.ndarray
    speed_limits_mps: np.ndarray

    def speed_limit_at(self, s_m: float) -> float:
        lane = int(
            np.clip(np.searchsorted(self.lane_start_s_m, s_m, side="right") - 1, 0, len(self.speed_limits_mps) - 1)
        )
        return float(self.speed_limits_mps[lane])


def route_lane_indices(road_map: RoadMap, ego_xy_m: np.ndarray) -> list[int]:
    """The map's route, or (a map without one) the nearest lane followed through first successors."""
    if road_map.route:
        return [road_map.lane_index(lane_id) for lane_id in road_map.route]
    if not road_map.lane_ids:
        raise ValueError("the expert follows lanes: the map has none")
    distances = [np.min(np.linalg.norm(c - ego_xy_m, axis=1)) for c in road_map.centerlines]
    chain = [int(np.argmin(distances))]
    while road_map.successors[chain[-1]]:
        successor = road_map.successors[chain[-1]][0]
        if successor not in road_map.lane_ids or road_map.lane_index(successor) in chain:
            break  # a dangling id, or a loop: the route ends here
        chain.append(road_map.lane_index(successor))
    return chain


def route_frame(road_map: RoadMap, ego_xy_m: np.ndarray) -> RouteFrame:
    """The path the expert drives along (see ``route_lane_indices``)."""
    lanes = route_lane_indices(road_map, ego_xy_m)
    pieces = [make_path(road_map.centerlines[i]) for i in lanes]
    return RouteFrame(
        path=concatenate(pieces),
        lane_start_s_m=np.concatenate([[0.0], np.cumsum([p.length_m for p in pieces[:-1]])]),
        speed_limits_mps=np.array([road_map.speed_limits_mps[i] for i in lanes]),
    )


@dataclass(frozen=True)
class FrenetAgents:
    """Agents in the route frame: arc length s, lateral offset d (m), their rates (m/s), half sizes along/across (m)."""

    s_m: np.ndarray
    d_m: np.ndarray
    s_rate_mps: np.ndarray
    d_rate_mps: np.ndarray
    half_along_m: np.ndarray
    half_across_m: np.ndarray


def to_route_frame(route: Path, scene: SceneFrame) -> FrenetAgents:
    s, d = project(route, scene.agents_xy_m)
    yaw = pose_at(route, s)[1]
    c, sn = np.cos(yaw), np.sin(yaw)
    v = scene.agents_velocity_mps
    half_along, half_across = box_half_extents(scene.agents_yaw_rad - yaw, scene.agents_extent_m)
    return FrenetAgents(
        s_m=s,
        d_m=d,
        s_rate_mps=c * v[:, 0] + sn * v[:, 1],
        d_rate_mps=-sn * v[:, 0] + c * v[:, 1],
        half_along_m=half_along,
        half_across_m=half_across,
    )


def lane_obstacles(
    agents: FrenetAgents, ego_s_m: float, ego_speed_mps: float, ego_extent_m: np.ndarray, config: ExpertConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Gaps (m, bumper to bumper along the route, where they enter the lane) and along-route speeds of the
    agents that are, or will be within the horizon, in the ego's lane and not behind the ego by then."""
    times = np.arange(0.0, config.prediction_horizon_s + 1e-9, config.prediction_step_s)  # (T,)
    d = agents.d_m[:, None] + agents.d_rate_mps[:, None] * times  # (N, T)
    s = agents.s_m[:, None] + agents.s_rate_mps[:, None] * times
    half_width = 0.5 * ego_extent_m[1] + agents.half_across_m[:, None] + config.corridor_margin_m
    in_lane = np.abs(d) < half_width
    # Not yet passed: some of the agent would be ahead of the ego's rear (cruising on) less the margin.
    ego_rear = ego_s_m + ego_speed_mps * times - 0.5 * ego_extent_m[0] - config.pass_margin_m
    inside = in_lane & (s + agents.half_along_m[:, None] > ego_rear)
    follower = in_lane[:, 0] & (agents.s_m < ego_s_m)  # behind in the lane now: fast_follower_ttc_s's business
    relevant = inside.any(axis=1) & ~follower
    first = np.argmax(inside, axis=1)
    s_enter = s[np.arange(len(first)), first]
    gaps = s_enter - ego_s_m - 0.5 * ego_extent_m[0] - agents.half_along_m
    return gaps[relevant], agents.s_rate_mps[relevant]


def fast_follower_ttc_s(
    agents: FrenetAgents, ego_s_m: float, ego_speed_mps: float, ego_extent_m: np.ndarray, config: ExpertConfig
) -> float:
    """Time to collision (s, inf if none) with the nearest faster agent behind the ego in its lane."""
    in_lane = np.abs(agents.d_m) < 0.5 * ego_extent_m[1] + agents.half_across_m + config.corridor_margin_m
    behind = agents.s_m < ego_s_m
    closing = agents.s_rate_mps - ego_speed_mps
    candidates = in_lane & behind & (closing > 0.5)
    if not candidates.any():
        return float("inf")
    gaps = ego_s_m - agents.s_m - 0.5 * ego_extent_m[0] - agents.half_along_m
    return float(np.min(np.maximum(gaps[candidates], 0.0) / closing[candidates]))


def longitudinal_acceleration(
    speed_mps: float,
    speed_limit_mps: float,
    gaps_m: np.ndarray,
    obstacle_speeds_mps: np.ndarray,
    follower_ttc_s: float,
    config: ExpertConfig,
) -> float:
    """IDM against the most demanding obstacle; if nothing ahead asks to brake and a fast car closes in from
    behind, speed up to the limit at the escape acceleration."""
    idm = config.idm
    accel = float(
        np.min(
            idm_acceleration(
                np.full(len(gaps_m) + 1, speed_mps),
                speed_limit_mps,
                np.append(gaps_m, np.inf),
                speed_mps - np.append(obstacle_speeds_mps, 0.0),
                idm,
            )
        )
    )
    if accel >= 0.0 and follower_ttc_s < config.escape_ttc_s:
        accel = max(accel, min(config.escape_accel_mps2, max(0.0, speed_limit_mps - speed_mps) / TRAJECTORY_DT_S))
    return float(np.clip(accel, -idm.max_decel_mps2, max(idm.max_accel_mps2, config.escape_accel_mps2)))


def speed_profile(speed_mps: float, accel_mps2: float, speed_cap_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """Arc length advanced (m) and speed (m/s) at t = 0.1 .. 1.2 s under constant acceleration, speed kept in
    [0, cap] (trapezoidal: exact while the speed is linear in time)."""
    speeds = np.clip(speed_mps + accel_mps2 * _TIMES_S, 0.0, max(speed_cap_mps, speed_mps))
    previous = np.concatenate([[speed_mps], speeds[:-1]])
    return np.cumsum(0.5 * (previous + speeds) * TRAJECTORY_DT_S), speeds


def escape_advance_m(
    scene: SceneFrame, route: RouteFrame, accel_mps2: float, within_s: float, config: ExpertConfig
) -> tuple[np.ndarray, float] | None:
    """Where a faster car closes in from behind in the ego's lane, nearer than ``within_s`` in time: the arc
    length (m, (12,)) the ego advances at t = 0.1 .. 1.2 s speeding up to the lane's limit at ``accel_mps2``,
    and that time to collision (s). None where no car does."""
    (ego_s,), _ = project(route.path, scene.ego_xy_m[None])
    agents = to_route_frame(route.path, scene)
    ttc = fast_follower_ttc_s(agents, ego_s, scene.ego_speed_mps, scene.ego_extent_m, config)
    if ttc >= within_s:
        return None
    return speed_profile(scene.ego_speed_mps, accel_mps2, route.speed_limit_at(ego_s))[0], ttc


def plan_one(scene: SceneFrame, route: RouteFrame, config: ExpertConfig) -> np.ndarray:
    """(12, 3) ego-frame trajectory for one scene."""
    (ego_s,), (ego_d,) = project(route.path, scene.ego_xy_m[None])
    speed = scene.ego_speed_mps
    limit = route.speed_limit_at(ego_s)
    agents = to_route_frame(route.path, scene)
    gaps, obstacle_speeds = lane_obstacles(agents, ego_s, speed, scene.ego_extent_m, config)
    follower_ttc = fast_follower_ttc_s(agents, ego_s, speed, scene.ego_extent_m, config)
    accel = longitudinal_acceleration(speed, limit, gaps, obstacle_speeds, follower_ttc, config)
    advance, speeds = speed_profile(speed, accel, limit)
    # Back to the centreline along a smoothstep; the heading follows the lateral rate.
    u = np.clip(_TIMES_S / config.recovery_time_s, 0.0, 1.0)
    lateral = ego_d * (1.0 - u * u * (3.0 - 2.0 * u))
    lateral_rate = -ego_d * 6.0 * u * (1.0 - u) / config.recovery_time_s
    xy, path_yaw = pose_at(route.path, ego_s + advance, lateral)
    yaw = path_yaw + np.arctan2(lateral_rate, np.maximum(speeds, 1.0))
    return np.concatenate(
        [world_to_ego(xy, scene.ego_xy_m, scene.ego_yaw_rad), wrap_angle(yaw - scene.ego_yaw_rad)[:, None]], axis=1
    )


class ExpertPlanner:
    name = "expert"
    needs_raster = False

    def __init__(self, config: ExpertConfig | None = None) -> None:
        self.config = config or ExpertConfig()
        # Route frames by map object (a world sends its map once per episode; building one costs more than
        # a plan), each kept while its map lives.
        self._routes: MapCache[RouteFrame] = MapCache()

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        """(B, 12, 3) ego frame x_m, y_m, yaw_rad at t = 0.1 .. 1.2 s."""
        plans = [plan_one(item.scene, self.route(item), self.config) for item in batch]
        return np.array(plans).reshape(len(batch), TRAJECTORY_STEPS, 3)

    def route(self, item: PlanningInput) -> RouteFrame:
        """The route frame of ``item``'s map (see ``route_frame``); raises ValueError for a map without lanes."""
        return self._routes.get(item.road_map, lambda: route_frame(item.road_map, item.scene.ego_xy_m))
