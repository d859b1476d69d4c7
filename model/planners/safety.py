"""A safety layer for any planner (after SafetyNet, Vitelli et al. 2022): every plan is checked for
collisions and physical feasibility, and a failing one is replaced by a rule-based fallback.

Collisions: the ego's box along the plan (1.2 s) and then on at the plan's final speed and heading up
to ``braking_horizon_s``, against every agent ahead of or beside the ego under three predictions
(model.planners.prediction): constant velocity in the world frame, constant velocity in the route's
curvilinear frame, and lane following with the mock world's IDM — boxes grown by ``margin_m``. Agents
already overlapping the ego, or behind it, are not the plan's to avoid.

Feasibility, for the vehicle the world announced (``PlanningInput.vehicle``, from its hello; the default
VehicleParams only where no world announced one): path curvature within the steering limit
(tan(max_steer) / wheelbase), lateral acceleration v^2 kappa within the tyres' friction (mu g), braking
within the brakes and the tyres, acceleration within what the drive force leaves after rolling resistance
(dynamics.forces), and jerk within ``max_jerk_mps3``; each with a tolerance, since a learned plan is
noisy at 0.1 s.

A plan whose only fault is its timing along its path (beyond full drive, or short of full braking, from
the ego's speed) is first retimed to the vehicle's reach along that path (``within_reach``) and kept if that
passes every check. Otherwise the fallback is the expert's longitudinal logic on the route (stay in lane,
IDM brake to the safe speed); where that plan collides too, a straight stop at the tyres' limit.

Behind the ego, the layer may only speed it up: where a faster car closes in from behind in the ego's lane
(the expert's test, ``expert.escape_advance_m``), the plan that is to be driven (the planner's or its
replacement) is moved along its own path to at least the arc length of full drive up to the lane's limit,
and kept so only if that passes every check above. It never brakes for a car behind, and never trades
the front for the rear. Decisions are kept per batch in ``last_decisions`` (for the action's metadata, the
recording and eval's interventions).
"""

from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from dynamics.forces import GRAVITY_MPS2, rolling_resistance_n
from model.planners.base import (
    TRAJECTORY_DT_S,
    TRAJECTORY_STEPS,
    Planner,
    PlanningInput,
    planner_history,
    planner_raster_config,
)
from model.planners.expert import ExpertPlanner, escape_advance_m
from model.planners.prediction import Prediction, along_route, constant_velocity, lane_following_idm
from model.scene import SceneFrame, ego_to_world
from unity_protocol.messages import Environment, VehicleParams


@dataclass(frozen=True)
class VehicleLimits:
    """What a vehicle can do (level road, no wind): curvature 1/m, accelerations m/s^2."""

    max_curvature_per_m: float
    max_lateral_accel_mps2: float
    max_decel_mps2: float
    max_accel_mps2: float

    @classmethod
    def of(cls, vehicle: VehicleParams) -> "VehicleLimits":
        grip_n = vehicle.tyre_friction * vehicle.mass_kg * GRAVITY_MPS2
        rolling_n = rolling_resistance_n(vehicle, Environment())
        return cls(
            max_curvature_per_m=float(np.tan(vehicle.max_steer_rad)) / vehicle.wheelbase_m,
            max_lateral_accel_mps2=grip_n / vehicle.mass_kg,
            max_decel_mps2=(min(vehicle.max_brake_force_n, grip_n) + rolling_n) / vehicle.mass_kg,
            max_accel_mps2=max(0.0, min(vehicle.max_drive_force_n, grip_n) - rolling_n) / vehicle.mass_kg,
        )


def vehicle_of(item: PlanningInput) -> VehicleParams:
    """The world's vehicle, or the default one where no world announced it (offline use)."""
    return item.vehicle if item.vehicle is not None else VehicleParams()


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the checks; units m, s, m/s^2, m/s^3. The vehicle's own limits come with each input."""

    margin_m: float = 0.3  # added to every side of the agents' boxes
    braking_horizon_s: float = 3.0
    step_s: float = 0.1
    max_jerk_mps3: float = 30.0  # physical, not comfort (on the smoothed accelerations)
    smoothing_s: float = 0.3  # window of the plan's speeds behind its accelerations and jerk
    reach_tolerance_m: float = 1.0  # how far beyond full drive / full braking a waypoint may lie
    escape_ttc_s: float = 3.0  # a faster car behind nearer than this in time -> speed up (``_escape``)
    escape_tolerance_m: float = 0.2  # a plan this close to the escape's arc length is left as it is
    tolerance: float = 1.15  # a limit is exceeded when the plan asks more than tolerance x limit
    min_speed_for_curvature_mps: float = 1.0  # below it, heading changes are manoeuvring, not curvature


Check = Literal["collision", "infeasible", "retimed", "escape"]
"""What made the layer replace a plan: a predicted collision or an infeasible plan (the fallback drove), a plan
retimed to the vehicle's reach along its path, or an escape from a fast car behind (on top of any of these)."""


@dataclass(frozen=True)
class SafetyDecision:
    """What the layer did with one plan: ``passed`` or ``replaced``; why (text, and ``checks`` in the order
    they acted); the predicted time to collision."""

    action: Literal["passed", "replaced"]
    reason: str
    ttc_s: float | None = None
    retimable: bool = False  # its only fault is the timing along its path (reach_violation)
    checks: tuple[Check, ...] = ()

    @property
    def intervened(self) -> bool:
        return self.action == "replaced"


class SafetyLayer:
    """Wraps ``inner``; plans as it does, except that failing plans are replaced by the fallback."""

    def __init__(self, inner: Planner, config: SafetyConfig | None = None, name: str | None = None) -> None:
        self.inner = inner
        self.config = config or SafetyConfig()
        self.name = name or f"{inner.name}+safety"
        self.needs_raster = inner.needs_raster
        self.raster_config = planner_raster_config(inner)  # the inner planner reads the rasters
        self.history = planner_history(inner)  # and the past
        self.fallback = ExpertPlanner()
        self.last_decisions: list[SafetyDecision] = []

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        plans = np.array(self.inner.plan(batch), dtype=np.float64).reshape(len(batch), TRAJECTORY_STEPS, 3)
        decisions = []
        for i, item in enumerate(batch):
            decision = check_plan(plans[i], item, self.config)
            if decision.intervened:
                plans[i], decision = self._replacement(plans[i], item, decision)
            plans[i], decision = self._escape(plans[i], item, decision)
            decisions.append(decision)
        self.last_decisions = decisions
        return plans

    def _replacement(
        self, plan: np.ndarray, item: PlanningInput, decision: SafetyDecision
    ) -> tuple[np.ndarray, SafetyDecision]:
        """A plan whose only fault is its timing (beyond full drive or short of full braking from the ego's
        speed; a raster network does not see that speed) keeps its path at the vehicle's reach, where that is
        feasible and collision-free: braking instead of a little too much drive gets the ego rear-ended.
        Anything else goes to the fallback."""
        if decision.retimable:
            retimed = within_reach(plan, item.scene.ego_speed_mps, VehicleLimits.of(vehicle_of(item)))
            if not check_plan(retimed, item, self.config).intervened:
                return retimed, replace(
                    decision, reason=f"{decision.reason}; retimed to the vehicle's reach", checks=("retimed",)
                )
        return self._fallback(item), decision

    def _escape(
        self, plan: np.ndarray, item: PlanningInput, decision: SafetyDecision
    ) -> tuple[np.ndarray, SafetyDecision]:
        """``plan``, or, where a faster car closes in from behind, the same path driven at least as far as full
        drive up to the limit gets the ego at each time, if that passes every check (found in a 100-mile eval:
        the layer's feasible plans gathered speed more slowly than bare BCSSN's over-fast ones, and fast
        followers ran into the ego in 5 of 911 episodes)."""
        try:
            route = self.fallback.route(item)
        except ValueError:  # no lanes: nobody's lane to be followed in
            return plan, decision
        limits = VehicleLimits.of(vehicle_of(item))
        threat = escape_advance_m(
            item.scene, route, limits.max_accel_mps2, self.config.escape_ttc_s, self.fallback.config
        )
        if threat is None:
            return plan, decision
        escape_m, ttc_s = threat
        arc_m = _path_arc_m(plan)[1:]
        if (escape_m - arc_m).max() <= self.config.escape_tolerance_m:
            return plan, decision
        faster = along_path(plan, np.maximum(arc_m, escape_m))
        if check_plan(faster, item, self.config).intervened:
            return plan, decision
        why = f"a faster car closes in from behind (ttc {ttc_s:.1f} s): sped up along the plan's path"
        if decision.intervened:
            return faster, replace(decision, reason=f"{decision.reason}; {why}", checks=(*decision.checks, "escape"))
        return faster, SafetyDecision("replaced", why, ttc_s, checks=("escape",))

    def _fallback(self, item: PlanningInput) -> np.ndarray:
        try:
            plan = self.fallback.plan([item])[0]
        except ValueError:  # no lanes to follow
            plan = None
        if plan is None or collision_ttc_s(plan, item, self.config) is not None:
            plan = emergency_stop(item.scene, VehicleLimits.of(vehicle_of(item)))
        return plan


def check_plan(plan: np.ndarray, item: PlanningInput, config: SafetyConfig) -> SafetyDecision:
    """The verdict on one (12, 3) ego-frame plan."""
    limits = VehicleLimits.of(vehicle_of(item))
    infeasible = feasibility_violation(plan, item.scene, limits, config)
    if infeasible is not None:
        return SafetyDecision("replaced", f"infeasible: {infeasible}", checks=("infeasible",))
    unreachable = reach_violation(plan, item.scene.ego_speed_mps, limits, config)
    if unreachable is not None:
        return SafetyDecision("replaced", f"infeasible: {unreachable}", retimable=True, checks=("infeasible",))
    ttc = collision_ttc_s(plan, item, config)
    if ttc is not None:
        return SafetyDecision("replaced", "collision", ttc, checks=("collision",))
    return SafetyDecision("passed", "ok")


def feasibility_violation(
    plan: np.ndarray, scene: SceneFrame, limits: VehicleLimits, config: SafetyConfig
) -> str | None:
    """The first of ``limits`` the plan exceeds ('curvature', 'lateral acceleration', ...), or None.

    Longitudinally, the plan's own accelerations and jerk are taken over ``smoothing_s`` windows (a learned
    plan's 0.1 s steps are noisy); its start is judged by reach, apart (``reach_violation``): from the ego's
    speed now, at full drive or full braking, the vehicle must get within ``reach_tolerance_m`` of every
    waypoint's arc length (a raster network cannot see the ego's speed, so its first step's speed is often off
    by a few m/s, which a controller absorbs)."""
    dt, tol = TRAJECTORY_DT_S, config.tolerance
    points = np.vstack([[0.0, 0.0], plan[:, :2]])
    distance = np.linalg.norm(np.diff(points, axis=0), axis=1)
    speeds = distance / dt
    headings = np.unwrap(np.concatenate([[0.0], plan[:, 2]]))
    moving = speeds > config.min_speed_for_curvature_mps
    curvature = np.abs(np.diff(headings))[moving] / distance[moving]
    if curvature.size and curvature.max() > tol * limits.max_curvature_per_m:
        return f"curvature {curvature.max():.3f} 1/m over the steering limit {limits.max_curvature_per_m:.3f}"
    if curvature.size and (speeds[moving] ** 2 * curvature).max() > tol * limits.max_lateral_accel_mps2:
        return f"lateral acceleration over the tyres' friction {limits.max_lateral_accel_mps2:.1f} m/s^2"
    window = max(1, round(config.smoothing_s / dt))
    smooth = speeds[: len(speeds) // window * window].reshape(-1, window).mean(axis=1)
    accel = np.diff(smooth) / (window * dt)
    if accel.size and accel.min() < -tol * limits.max_decel_mps2:
        return f"braking {-accel.min():.1f} m/s^2 over the vehicle's {limits.max_decel_mps2:.1f}"
    if accel.size and accel.max() > tol * limits.max_accel_mps2:
        return f"acceleration {accel.max():.1f} m/s^2 over the drive force's {limits.max_accel_mps2:.1f}"
    jerk = np.abs(np.diff(accel)) / (window * dt)
    if jerk.size and jerk.max() > config.max_jerk_mps3:
        return f"jerk {jerk.max():.0f} m/s^3"
    return None


def reach_violation(plan: np.ndarray, speed_mps: float, limits: VehicleLimits, config: SafetyConfig) -> str | None:
    """Whether the plan's waypoints (t = 0.1 .. 1.2 s) lie, along its path, beyond what full drive or full
    braking from ``speed_mps`` reaches, by more than the tolerance."""
    arc_m = _path_arc_m(plan)[1:]
    nearest, farthest = _reach_m(speed_mps, limits)
    if (arc_m - farthest).max() > config.reach_tolerance_m:
        return f"acceleration: {(arc_m - farthest).max():.1f} m beyond full drive from {speed_mps:.1f} m/s"
    if (nearest - arc_m).max() > config.reach_tolerance_m:
        return f"braking: {(nearest - arc_m).max():.1f} m short of full braking from {speed_mps:.1f} m/s"
    return None


def within_reach(plan: np.ndarray, speed_mps: float, limits: VehicleLimits) -> np.ndarray:
    """``plan``'s path (ego frame, (12, 3)) with each waypoint moved along it to within what full braking and
    full drive from ``speed_mps`` reach at its time, never backwards; past the path's end it goes on straight."""
    nearest, farthest = _reach_m(speed_mps, limits)
    return along_path(plan, np.maximum.accumulate(np.clip(_path_arc_m(plan)[1:], nearest, farthest)))


def along_path(plan: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The waypoints at arc lengths ``target`` (m, (12,), non-decreasing) along ``plan``'s path (ego frame,
    (12, 3), from the ego at 0); past the path's end it goes on straight at the last heading."""
    arc = _path_arc_m(plan)
    points = np.vstack([[0.0, 0.0], plan[:, :2]])
    yaw = np.unwrap(np.concatenate([[0.0], plan[:, 2]]))
    beyond = np.maximum(target - arc[-1], 0.0)
    x = np.interp(target, arc, points[:, 0]) + beyond * np.cos(yaw[-1])
    y = np.interp(target, arc, points[:, 1]) + beyond * np.sin(yaw[-1])
    return np.stack([x, y, np.interp(target, arc, yaw)], axis=1)


def _path_arc_m(plan: np.ndarray) -> np.ndarray:
    """(13,) arc length along the plan from the ego (0) through its 12 waypoints."""
    points = np.vstack([[0.0, 0.0], plan[:, :2]])
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def _reach_m(speed_mps: float, limits: VehicleLimits) -> tuple[np.ndarray, np.ndarray]:
    """(12,) each, at t = 0.1 .. 1.2 s: the arc length full braking (to a stop) and full drive reach."""
    t = TRAJECTORY_DT_S * np.arange(1, TRAJECTORY_STEPS + 1)
    farthest = speed_mps * t + 0.5 * limits.max_accel_mps2 * t**2
    stop_s = speed_mps / limits.max_decel_mps2
    nearest = np.where(t < stop_s, speed_mps * t - 0.5 * limits.max_decel_mps2 * t**2, 0.5 * speed_mps * stop_s)
    return nearest, farthest


def collision_ttc_s(plan: np.ndarray, item: PlanningInput, config: SafetyConfig) -> float | None:
    """First time (s) the ego's box along ``plan`` (extended to the braking horizon) meets a predicted agent box."""
    scene = item.scene
    if len(scene.agents_xy_m) == 0:
        return None
    times, ego_xy, ego_yaw = _ego_path(plan, scene, config)
    candidates = _relevant_agents(scene)
    if not candidates.any():
        return None
    extent = scene.agents_extent_m[candidates] + 2 * config.margin_m
    first = None
    for prediction in _predictions(item, times, candidates):
        hits = _overlap(
            ego_xy[:, None], ego_yaw[:, None], scene.ego_extent_m, prediction.xy_m, prediction.yaw_rad, extent
        )
        hit_times = times[hits.any(axis=1)]
        if hit_times.size:
            first = hit_times[0] if first is None else min(first, hit_times[0])
    return None if first is None else float(first)


def emergency_stop(scene: SceneFrame, limits: VehicleLimits) -> np.ndarray:
    """Straight ahead, braking at the vehicle's limit to a stop: (12, 3) ego frame."""
    decel = limits.max_decel_mps2
    t = TRAJECTORY_DT_S * np.arange(1, TRAJECTORY_STEPS + 1)
    v0 = scene.ego_speed_mps
    t_stop = v0 / decel
    travelled = np.where(t < t_stop, v0 * t - 0.5 * decel * t**2, 0.5 * v0 * t_stop)
    return np.stack([travelled, np.zeros_like(t), np.zeros_like(t)], axis=1)


def _ego_path(plan: np.ndarray, scene: SceneFrame, config: SafetyConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (T,), world xy (T, 2) and yaw (T,) of the ego: the plan, then on at its final speed and heading."""
    last, before = plan[-1], plan[-2]
    final_speed = np.linalg.norm(last[:2] - before[:2]) / TRAJECTORY_DT_S
    plan_times = TRAJECTORY_DT_S * np.arange(1, TRAJECTORY_STEPS + 1)
    extra = np.arange(plan_times[-1] + config.step_s, config.braking_horizon_s + 1e-9, config.step_s)
    ahead = (extra - plan_times[-1])[:, None] * final_speed * np.array([np.cos(last[2]), np.sin(last[2])])
    xy_ego = np.vstack([plan[:, :2], last[:2] + ahead])
    yaw_ego = np.concatenate([plan[:, 2], np.full(len(extra), last[2])])
    times = np.round(np.concatenate([plan_times, extra]), 9)  # arange accumulates: 3.0000000000000018
    return times, ego_to_world(xy_ego, scene.ego_xy_m, scene.ego_yaw_rad), yaw_ego + scene.ego_yaw_rad


def _relevant_agents(scene: SceneFrame) -> np.ndarray:
    """Agents the plan must avoid: not already overlapping the ego, and not behind it."""
    c, s = np.cos(scene.ego_yaw_rad), np.sin(scene.ego_yaw_rad)
    relative = scene.agents_xy_m - scene.ego_xy_m
    along = relative @ np.array([c, s])
    not_behind = along > -0.5 * scene.ego_extent_m[0]
    now = _overlap(
        scene.ego_xy_m[None, None],
        np.array([[scene.ego_yaw_rad]]),
        scene.ego_extent_m,
        scene.agents_xy_m[None],
        scene.agents_yaw_rad[None],
        scene.agents_extent_m,
    )[0]
    return not_behind & ~now


def _predictions(item: PlanningInput, times: np.ndarray, candidates: np.ndarray) -> Iterator[Prediction]:
    """The candidate agents' predicted motion (model.planners.prediction); on a map without lanes, only
    constant velocity. Lane following sees every agent (a candidate's leader need not be one)."""
    scene = _subset(item.scene, candidates)
    yield constant_velocity(scene, times)
    if not item.road_map.lane_ids:
        return
    yield along_route(scene, item.road_map, times)
    everyone = lane_following_idm(item.scene, item.road_map, times)
    yield Prediction(everyone.xy_m[:, candidates], everyone.yaw_rad[:, candidates])


def _subset(scene: SceneFrame, mask: np.ndarray) -> SceneFrame:
    return replace(
        scene,
        agents_xy_m=scene.agents_xy_m[mask],
        agents_yaw_rad=scene.agents_yaw_rad[mask],
        agents_extent_m=scene.agents_extent_m[mask],
        agents_velocity_mps=scene.agents_velocity_mps[mask],
        agents_class=scene.agents_class[mask],
        agents_track_id=scene.agents_track_id[mask],
    )


def _overlap(
    xy_a: np.ndarray, yaw_a: np.ndarray, extent_a: np.ndarray, xy_b: np.ndarray, yaw_b: np.ndarray, extent_b: np.ndarray
) -> np.ndarray:
    """Separating-axis test of oriented boxes, broadcast over leading axes: xy (..., 2), yaw (...), extent (..., 2)."""

    def axes(yaw: np.ndarray) -> np.ndarray:
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # (..., 2 axes, 2)

    ax_a, ax_b = axes(yaw_a), axes(yaw_b)
    half_a, half_b = 0.5 * np.asarray(extent_a), 0.5 * np.asarray(extent_b)
    centre = xy_b - xy_a
    separated = np.zeros(np.broadcast_shapes(centre.shape[:-1], np.shape(yaw_b)), dtype=bool)
    for axis in (ax_a[..., 0, :], ax_a[..., 1, :], ax_b[..., 0, :], ax_b[..., 1, :]):
        distance = np.abs(np.sum(centre * axis, -1))
        separated |= distance > _reach(ax_a, half_a, axis) + _reach(ax_b, half_b, axis)
    return ~separated


def _reach(box_axes: np.ndarray, half_extent: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Half the length of a box's projection on ``axis``."""
    return half_extent[..., 0] * np.abs(np.sum(box_axes[..., 0, :] * axis, -1)) + half_extent[..., 1] * np.abs(
        np.sum(box_axes[..., 1, :] * axis, -1)
    )
