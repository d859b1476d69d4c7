"""Planner waypoints -> Controls: pure-pursuit steering plus a speed loop with force feed-forward.

Waypoints are the planner's output: an array (N, 3) of (x_m, y_m, yaw_rad) in the ego frame (origin
at the vehicle's CG, x along its heading, y left) at t = dt, 2 dt, ..., N dt (dt = 0.1 s).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dynamics.forces import drag_force_n, grade_force_n, rolling_resistance_n
from dynamics.state import VehicleState
from unity_protocol.messages import TRAJECTORY_DT_S, Controls, Environment, VehicleParams


@dataclass(frozen=True)
class ControllerGains:
    """Tuning. Pure pursuit looks ``lookahead_time_s`` * speed ahead (at least ``min_lookahead_m``,
    which must exceed the CG-to-rear-axle distance) from the rear axle. The speed loop fits a line
    to the planned speeds of the first ``speed_fit_s`` seconds (the planned speed now and the
    planned acceleration), feeds the acceleration forward and closes the speed error within about
    ``speed_time_constant_s``, with a slow integral for what the feed-forward misses."""

    lookahead_time_s: float = 0.6
    min_lookahead_m: float = 3.0
    speed_fit_s: float = 0.5
    speed_time_constant_s: float = 0.5
    speed_integral_gain_1ps: float = 0.3
    max_speed_integral_mps_s: float = 3.0
    stop_speed_mps: float = 0.3


@dataclass(frozen=True)
class ControllerMemory:
    """The controller's only state, one per vehicle: the integral of the speed error (m/s * s)."""

    speed_error_integral_mps_s: float = 0.0


@dataclass(frozen=True)
class ControlResult:
    """Controls for the vehicle, the memory for the next call, and what they were computed from."""

    controls: Controls
    memory: ControllerMemory
    target_speed_mps: float
    target_acceleration_mps2: float
    curvature_1pm: float
    lookahead_point_ego_m: tuple[float, float]


def planned_speeds_mps(waypoints_ego: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
    """Speed of each segment from the vehicle (origin) through the waypoints: (N,), at t = (i - 1/2) dt."""
    path = np.vstack([np.zeros((1, 2)), waypoints_ego[:, :2]])
    return np.linalg.norm(np.diff(path, axis=0), axis=1) / dt_s


def lookahead_point(
    waypoints_ego: NDArray[np.float64], origin: tuple[float, float], distance_m: float
) -> NDArray[np.float64]:
    """The first point of the path (origin (0, 0) then the waypoints) at ``distance_m`` from ``origin``.

    Where the whole path lies closer, the last waypoint's heading is followed straight on.
    Scalar float arithmetic on purpose: it runs once per world step, and on a dozen points numpy's per-call cost
    was ten times the arithmetic. Against the numpy form it differs only in the last bit, where BLAS fused a
    multiply-add (bounded in tests/test_dynamics_controller.py).
    """
    cx, cy = origin
    sx, sy = 0.0, 0.0
    for ex, ey in waypoints_ego[:, :2].tolist():
        if math.sqrt((ex - cx) * (ex - cx) + (ey - cy) * (ey - cy)) >= distance_m:
            t = _circle_exit(sx - cx, sy - cy, ex - sx, ey - sy, distance_m)
            return np.array([sx + t * (ex - sx), sy + t * (ey - sy)])
        sx, sy = ex, ey
    yaw = float(waypoints_ego[-1, 2])
    hx, hy = math.cos(yaw), math.sin(yaw)
    t = _circle_exit(sx - cx, sy - cy, hx, hy, distance_m)
    return np.array([sx + t * hx, sy + t * hy])


def _circle_exit(px: float, py: float, dx: float, dy: float, radius: float) -> float:
    """Largest t with |p + t d| = radius (p inside the circle, or on its edge)."""
    a = dx * dx + dy * dy
    b = 2.0 * (px * dx + py * dy)
    c = (px * px + py * py) - radius * radius
    if a == 0.0:
        return 0.0
    return (-b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a)


def planned_speed_and_acceleration(
    waypoints_ego: NDArray[np.float64], dt_s: float, fit_s: float
) -> tuple[float, float]:
    """(speed now m/s, acceleration m/s^2) of one plan: ``planned_speeds_and_accelerations`` of a batch of one."""
    speeds, accelerations = planned_speeds_and_accelerations(waypoints_ego[None], dt_s, fit_s)
    return float(speeds[0]), float(accelerations[0])


def planned_speeds_and_accelerations(
    waypoints_ego: NDArray[np.float64], dt_s: float, fit_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(B,) speeds now m/s and (B,) accelerations m/s^2 of B plans (B, N, 3): a least-squares line through each
    plan's segment speeds of the first ``fit_s`` seconds (at least two segments), evaluated at t = 0; no speed is
    negative. One ``np.polyfit`` for the batch (its sample times are the same for every plan): with a 2-D ``y``
    it solves all the lines in one LAPACK call, the same numbers as a call per plan (tests/test_dynamics_controller
    checks it), and per plan it was the controller's largest cost."""
    path = np.concatenate([np.zeros((waypoints_ego.shape[0], 1, 2)), waypoints_ego[:, :, :2]], axis=1)
    speeds = np.linalg.norm(np.diff(path, axis=1), axis=2) / dt_s
    count = min(speeds.shape[1], max(2, round(fit_s / dt_s)))
    times = (np.arange(count) + 0.5) * dt_s
    acceleration, speed_now = np.polyfit(times, speeds[:, :count].T, 1)
    return np.maximum(speed_now, 0.0), acceleration


def pure_pursuit(
    waypoints_ego: NDArray[np.float64], state: VehicleState, params: VehicleParams, gains: ControllerGains
) -> tuple[float, float, NDArray[np.float64]]:
    """(steering_rad clamped to the vehicle's limit, curvature 1/m left +, look-ahead point (2,) ego frame).

    Pure pursuit from the rear axle: the arc through the look-ahead point, tangent to the rear axle's
    velocity. At speed the rear tyres slip, so that velocity is not the heading; using the heading would
    leave a steady offset to the outside of every curve (a kinematic model's rear axle does not slip, and
    there the two agree). The one pure pursuit of the project: the server's controller and the mock
    world's kinematic ego both steer with it."""
    distance = max(gains.min_lookahead_m, gains.lookahead_time_s * state.speed_mps)
    b = params.cg_to_rear_axle_m
    point = lookahead_point(waypoints_ego, (-b, 0.0), distance)
    slip = math.atan2(state.lateral_velocity_mps - b * state.yaw_rate_radps, max(state.speed_mps, 1e-3))
    lateral_to_velocity = -math.sin(slip) * (point[0] + b) + math.cos(slip) * point[1]
    curvature = float(2.0 * lateral_to_velocity / distance**2)
    steering = math.atan(params.wheelbase_m * curvature)
    return min(max(steering, -params.max_steer_rad), params.max_steer_rad), curvature, point


def resistance_n(state: VehicleState, params: VehicleParams, env: Environment) -> float:
    """Force the tyres must deliver to hold the current speed: rolling + drag + grade."""
    return rolling_resistance_n(params, env) + drag_force_n(state, params, env) + grade_force_n(params, env)


@dataclass(frozen=True)
class TrajectoryController:
    """Pure function of its inputs and a :class:`ControllerMemory`; keep one memory per vehicle."""

    gains: ControllerGains = field(default_factory=ControllerGains)
    waypoint_dt_s: float = TRAJECTORY_DT_S

    def compute(
        self,
        waypoints_ego: NDArray[np.float64],
        state: VehicleState,
        params: VehicleParams,
        env: Environment,
        dt_s: float,
        memory: ControllerMemory = ControllerMemory(),
    ) -> ControlResult:
        """Controls that follow ``waypoints_ego`` (N, 3) from ``state`` for the next ``dt_s`` seconds."""
        waypoints = np.asarray(waypoints_ego, dtype=np.float64)
        if waypoints.ndim != 2:
            raise ValueError(f"waypoints must be an (N >= 2, 3) array of x_m, y_m, yaw_rad, got {waypoints.shape}")
        (result,) = self.compute_batch(waypoints[None], [state], [params], [env], dt_s, [memory])
        return result

    def compute_batch(
        self,
        waypoints_ego: NDArray[np.float64],
        states: list[VehicleState],
        params: list[VehicleParams],
        envs: list[Environment],
        dt_s: float,
        memories: list[ControllerMemory],
    ) -> list[ControlResult]:
        """``compute`` for B vehicles at once: ``waypoints_ego`` (B, N, 3), the other arguments one per vehicle.
        The speed fit is one call for the batch; pure pursuit and the speed loop stay scalar per vehicle (on a
        dozen points numpy's per-call cost exceeds their arithmetic, bench/bench_controller.py)."""
        waypoints = np.asarray(waypoints_ego, dtype=np.float64)
        if waypoints.ndim != 3 or waypoints.shape[2] != 3 or waypoints.shape[1] < 2:
            raise ValueError(f"waypoints must be a (B, N >= 2, 3) array of x_m, y_m, yaw_rad, got {waypoints.shape}")
        targets, accelerations = planned_speeds_and_accelerations(waypoints, self.waypoint_dt_s, self.gains.speed_fit_s)
        return [
            self._control(w, state, p, env, dt_s, memory, target, acceleration)
            for w, state, p, env, memory, target, acceleration in zip(
                waypoints, states, params, envs, memories, targets.tolist(), accelerations.tolist(), strict=True
            )
        ]

    def _control(
        self,
        waypoints: NDArray[np.float64],
        state: VehicleState,
        params: VehicleParams,
        env: Environment,
        dt_s: float,
        memory: ControllerMemory,
        target_mps: float,
        planned_acceleration_mps2: float,
    ) -> ControlResult:
        steering, curvature, point = pure_pursuit(waypoints, state, params, self.gains)
        drive, brake, memory = self._speed_loop(target_mps, planned_acceleration_mps2, state, params, env, dt_s, memory)
        return ControlResult(
            controls=Controls(drive_force_n=drive, brake_force_n=brake, steering_rad=steering),
            memory=memory,
            target_speed_mps=target_mps,
            target_acceleration_mps2=planned_acceleration_mps2,
            curvature_1pm=curvature,
            lookahead_point_ego_m=(float(point[0]), float(point[1])),
        )

    def _speed_loop(
        self,
        target_mps: float,
        planned_acceleration_mps2: float,
        state: VehicleState,
        params: VehicleParams,
        env: Environment,
        dt_s: float,
        memory: ControllerMemory,
    ) -> tuple[float, float, ControllerMemory]:
        """(drive, brake, memory): m a_desired + resistances, split into drive or brake and clamped."""
        gains = self.gains
        if target_mps < gains.stop_speed_mps and state.speed_mps < gains.stop_speed_mps:
            # Standing still: hold with the full brake and forget the integral, so it cannot creep.
            return 0.0, params.max_brake_force_n, ControllerMemory()
        error = target_mps - state.speed_mps
        limit = gains.max_speed_integral_mps_s
        integral = min(max(memory.speed_error_integral_mps_s + error * dt_s, -limit), limit)
        acceleration = (
            planned_acceleration_mps2 + error / gains.speed_time_constant_s + gains.speed_integral_gain_1ps * integral
        )
        force = params.mass_kg * acceleration + resistance_n(state, params, env)
        drive = min(max(force, 0.0), params.max_drive_force_n)
        brake = min(max(-force, 0.0), params.max_brake_force_n)
        return drive, brake, ControllerMemory(integral)
