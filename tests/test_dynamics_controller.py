"""TrajectoryController in closed loop with the dynamic model: tracking a constant-curvature arc
(constant speed, speeding up, slowing down, wind and grade), stopping, limits."""

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from dynamics import (
    ControllerMemory,
    DynamicBicycle,
    Environment,
    TrajectoryController,
    VehicleParams,
    VehicleState,
)
from dynamics.controller import lookahead_point

PARAMS = VehicleParams()
RADIUS_M = 50.0  # arc centred at (0, RADIUS_M): starts at the origin heading +x, turns left
STEP_S = 0.1


@dataclass(frozen=True)
class Tracking:
    max_lateral_m: float
    rms_lateral_m: float
    max_speed_error_mps: float
    settled_speed_error_mps: float  # after the first 5 s and 3 s after any speed change


def _arc_waypoints(state: VehicleState, speed_at: Callable[[float], float], now_s: float) -> np.ndarray:
    """The reference as a planner would send it: 12 ego-frame waypoints along the arc from the
    vehicle's projection onto it, spaced by the reference speed profile."""
    times = np.arange(1, 13) * STEP_S
    fine = np.linspace(0.0, times[-1], 121)
    arc_length = np.interp(
        times,
        fine,
        np.concatenate(
            [
                [0.0],
                np.cumsum(
                    0.5
                    * np.diff(fine)
                    * (
                        np.array([speed_at(now_s + t) for t in fine[:-1]])
                        + np.array([speed_at(now_s + t) for t in fine[1:]])
                    )
                ),
            ]
        ),
    )
    angle = math.atan2(state.x_m, RADIUS_M - state.y_m) + arc_length / RADIUS_M
    dx = RADIUS_M * np.sin(angle) - state.x_m
    dy = RADIUS_M - RADIUS_M * np.cos(angle) - state.y_m
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    return np.stack([c * dx + s * dy, -s * dx + c * dy, angle - state.yaw_rad], axis=1)


CALM = Environment()


def _track(
    speed_at: Callable[[float], float], seconds: float, env: Environment = CALM, settle_from_s: float = 5.0
) -> Tracking:
    controller, model, memory = TrajectoryController(), DynamicBicycle(), ControllerMemory()
    v0 = speed_at(0.0)
    state = VehicleState(speed_mps=v0, yaw_rate_radps=v0 / RADIUS_M)
    lateral, speed_error, settled = [], [], []
    for k in range(round(seconds / STEP_S)):
        now = k * STEP_S
        result = controller.compute(_arc_waypoints(state, speed_at, now), state, PARAMS, env, STEP_S, memory)
        memory = result.memory
        state = model.step(state, result.controls, PARAMS, env, STEP_S)
        lateral.append(math.hypot(state.x_m, RADIUS_M - state.y_m) - RADIUS_M)
        error = abs(state.speed_mps - speed_at(now + STEP_S))
        speed_error.append(error)
        if now >= settle_from_s:
            settled.append(error)
    lateral_m = np.array(lateral)
    return Tracking(
        float(np.abs(lateral_m).max()), float(np.sqrt(np.mean(lateral_m**2))), max(speed_error), max(settled)
    )


def test_tracks_an_arc_at_10_mps() -> None:
    tracking = _track(lambda t: 10.0, 30.0)  # 300 m, 6 rad of the 50 m arc
    assert tracking.max_lateral_m < 0.05
    assert tracking.rms_lateral_m < 0.02
    assert tracking.max_speed_error_mps < 0.05


def test_tracks_an_arc_while_speeding_up_from_10_to_15_mps() -> None:
    tracking = _track(lambda t: 10.0 + float(np.clip(t - 5.0, 0.0, 5.0)), 20.0, settle_from_s=13.0)
    assert tracking.max_lateral_m < 0.1
    assert tracking.max_speed_error_mps < 0.3
    assert tracking.settled_speed_error_mps < 0.05


def test_tracks_an_arc_while_slowing_from_15_to_8_mps() -> None:
    tracking = _track(lambda t: 15.0 - float(np.clip(t - 5.0, 0.0, 7.0)), 20.0, settle_from_s=15.0)
    assert tracking.max_lateral_m < 0.15
    assert tracking.max_speed_error_mps < 0.3
    assert tracking.settled_speed_error_mps < 0.05


def test_feed_forward_holds_speed_into_a_head_wind_uphill() -> None:
    env = Environment(wind_x_mps=-8.0, wind_y_mps=3.0, road_grade_rad=0.05)
    tracking = _track(lambda t: 12.0, 20.0, env)
    assert tracking.max_lateral_m < 0.05
    assert tracking.max_speed_error_mps < 0.05


def test_stop_trajectory_brakes_and_holds() -> None:
    standing = np.zeros((12, 3))
    uphill = Environment(road_grade_rad=0.1)
    result = TrajectoryController().compute(standing, VehicleState(speed_mps=0.1), PARAMS, uphill, STEP_S)
    assert result.controls.drive_force_n == 0.0
    assert result.controls.brake_force_n == PARAMS.max_brake_force_n
    assert result.memory == ControllerMemory()


def test_slowing_trajectory_brakes() -> None:
    slow = np.stack([np.arange(1, 13) * 0.5, np.zeros(12), np.zeros(12)], axis=1)  # 5 m/s
    result = TrajectoryController().compute(slow, VehicleState(speed_mps=15.0), PARAMS, Environment(), STEP_S)
    assert result.controls.brake_force_n > 0.0 and result.controls.drive_force_n == 0.0
    assert result.target_speed_mps == pytest.approx(5.0)


def test_controls_stay_within_the_vehicle_limits() -> None:
    sharp = np.array([[0.0, 3.0 * i, math.pi / 2] for i in range(1, 13)])  # fast and straight to the left
    result = TrajectoryController().compute(sharp, VehicleState(speed_mps=2.0), PARAMS, Environment(), STEP_S)
    assert result.controls.drive_force_n == PARAMS.max_drive_force_n
    assert result.controls.steering_rad == PARAMS.max_steer_rad
    mirrored = sharp * np.array([1.0, -1.0, -1.0])
    assert (
        TrajectoryController()
        .compute(mirrored, VehicleState(speed_mps=2.0), PARAMS, Environment(), STEP_S)
        .controls.steering_rad
        == -PARAMS.max_steer_rad
    )


def test_refuses_a_malformed_trajectory() -> None:
    with pytest.raises(ValueError, match="waypoints"):
        TrajectoryController().compute(np.zeros((12, 2)), VehicleState(), PARAMS, Environment(), STEP_S)


def test_stops_at_a_stop_line_and_stays() -> None:
    """Straight road, stop line 30 m ahead of a car at 10 m/s: the planner asks for the constant
    deceleration that ends at the line (1.67 m/s^2), re-planned every step from where the car is."""
    stop_x_m, deceleration = 30.0, 10.0**2 / (2 * 30.0)
    controller, model, memory = TrajectoryController(), DynamicBicycle(), ControllerMemory()
    state = VehicleState(speed_mps=10.0)
    for _ in range(150):
        x, waypoints = state.x_m, []
        for _ in range(12):
            x = min(x + math.sqrt(2.0 * deceleration * max(stop_x_m - x, 0.0)) * STEP_S, stop_x_m)
            waypoints.append((x - state.x_m, 0.0, 0.0))
        result = controller.compute(np.array(waypoints), state, PARAMS, CALM, STEP_S, memory)
        memory = result.memory
        state = model.step(state, result.controls, PARAMS, CALM, STEP_S)
    assert state.speed_mps == 0.0
    assert stop_x_m - 1.0 < state.x_m <= stop_x_m + 0.2


def _lookahead_by_numpy(waypoints: np.ndarray, origin: tuple[float, float], distance_m: float) -> np.ndarray:
    """An independent form of the look-ahead point: all distances at once, then the segment's circle crossing
    solved with numpy's polynomial roots."""
    path = np.vstack([np.zeros((1, 2)), waypoints[:, :2]])
    centre = np.asarray(origin)
    outside = np.flatnonzero(np.linalg.norm(path[1:] - centre, axis=1) >= distance_m)
    if outside.size:
        start, direction = path[outside[0]], path[outside[0] + 1] - path[outside[0]]
    else:
        start, direction = path[-1], np.array([math.cos(waypoints[-1, 2]), math.sin(waypoints[-1, 2])])
    offset = start - centre
    roots = np.roots([direction @ direction, 2.0 * offset @ direction, offset @ offset - distance_m**2])
    return start + float(np.max(roots.real)) * direction


def test_the_lookahead_point_is_where_the_path_leaves_the_circle() -> None:
    """Random plans (straight, curved, noisy, standing, reversing): the scalar look-ahead agrees with the numpy
    form to well below a millimetre, and lies on the circle."""
    rng = np.random.default_rng(7)
    times = np.arange(1, 13) * STEP_S
    for case in range(2_000):
        speed = rng.uniform(-2.0, 25.0)
        curvature = rng.normal(0.0, 0.05)
        x = speed * times + rng.normal(0.0, 0.3, 12) * (case % 3 == 0)
        y = 0.5 * curvature * x**2 + rng.normal(0.0, 0.2, 12) * (case % 2 == 0)
        waypoints = np.stack([x, y, np.arctan(curvature * x)], axis=1)
        if case % 11 == 0:
            waypoints[:, :2] = 0.0
        origin, distance = (-rng.uniform(1.0, 2.0), 0.0), rng.uniform(3.0, 15.0)
        point = lookahead_point(waypoints, origin, distance)
        assert math.dist(point, origin) == pytest.approx(distance, abs=1e-9)
        np.testing.assert_allclose(point, _lookahead_by_numpy(waypoints, origin, distance), rtol=0, atol=1e-9)
