"""The controller's batch (one speed fit for every plan of a planning batch) against the controller of one plan
with its own ``np.polyfit``, as it was before the batch: the same controls."""

import numpy as np

from dynamics import ControllerMemory, Environment, TrajectoryController, VehicleParams, VehicleState
from dynamics.controller import planned_speeds_and_accelerations, pure_pursuit

PARAMS = VehicleParams()


def _plans(count: int, seed: int) -> np.ndarray:
    """Random plans: speeds from standing to fast, some braking, some turning, a few standing still."""
    rng = np.random.default_rng(seed)
    speeds = rng.uniform(0.0, 25.0, (count, 1)) + rng.uniform(-4.0, 4.0, (count, 1)) * np.arange(12) * 0.1
    speeds = np.maximum(speeds, 0.0) * (rng.random((count, 1)) > 0.1)
    yaw = np.cumsum(rng.uniform(-0.05, 0.05, (count, 12)), axis=1)
    step = speeds * 0.1
    xy = np.cumsum(np.stack([step * np.cos(yaw), step * np.sin(yaw)], axis=2), axis=1)
    return np.concatenate([xy, yaw[:, :, None]], axis=2)


def _one_plan_fit(plan: np.ndarray) -> tuple[float, float]:
    """The speed fit of one plan as the controller made it before batches: np.polyfit of its own speeds."""
    path = np.vstack([np.zeros((1, 2)), plan[:, :2]])
    speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.1
    times = (np.arange(5) + 0.5) * 0.1
    acceleration, speed_now = np.polyfit(times, speeds[:5], 1)
    return max(float(speed_now), 0.0), float(acceleration)


def test_one_fit_for_the_batch_is_each_plans_own_fit():
    for count in (1, 7, 64, 256):
        plans = _plans(count, seed=count)
        speeds, accelerations = planned_speeds_and_accelerations(plans, 0.1, 0.5)
        expected = np.array([_one_plan_fit(plan) for plan in plans])
        # exactly here (LAPACK solves each right-hand side alike); the controller tests' tolerance at most
        np.testing.assert_allclose(speeds, expected[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(accelerations, expected[:, 1], rtol=0, atol=1e-9)


def test_the_batch_controls_are_each_vehicles_own():
    controller = TrajectoryController()
    plans = _plans(32, seed=3)
    rng = np.random.default_rng(4)
    states = [
        VehicleState(x_m=0.0, y_m=0.0, yaw_rad=0.0, speed_mps=float(v), yaw_rate_radps=float(r))
        for v, r in zip(rng.uniform(0, 20, 32), rng.uniform(-0.2, 0.2, 32), strict=True)
    ]
    memories = [ControllerMemory(float(m)) for m in rng.uniform(-2, 2, 32)]
    envs = [Environment(wind_x_mps=float(w)) for w in rng.uniform(-5, 5, 32)]
    batch = controller.compute_batch(plans, states, [PARAMS] * 32, envs, 0.1, memories)
    for plan, state, env, memory, result in zip(plans, states, envs, memories, batch, strict=True):
        alone = controller.compute(plan, state, PARAMS, env, 0.1, memory)
        assert result == alone
        target, acceleration = _one_plan_fit(plan)
        assert abs(result.target_speed_mps - target) <= 1e-9
        assert abs(result.target_acceleration_mps2 - acceleration) <= 1e-9
        assert result.controls.steering_rad == pure_pursuit(plan, state, PARAMS, controller.gains)[0]
