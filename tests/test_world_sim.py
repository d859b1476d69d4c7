"""MockWorld: determinism per seed, episode length, miles, metrics and their aggregate."""

import numpy as np
import pytest

from model.evaluation.episodes import EpisodeMetrics, miles_driven
from model.evaluation.result import EvalResult, RunSettings
from model.planners.constant_velocity import ConstantVelocityPlanner
from unity_protocol.codec import encode
from unity_protocol.messages import CollisionType
from world.loop import LOCAL_WORLD_ID, plan_action, run_local_episode
from world.scenarios import SCENARIOS, make_scenario, suite_schedule
from world.sim import MockWorld


def _observations(scenario: str, seed: int, steps: int) -> list[bytes]:
    world, planner = MockWorld(), ConstantVelocityPlanner()
    world.reset(scenario, seed, 0)
    road_map = world.road_map
    encoded = []
    for _ in range(steps):
        observation = world.observation(LOCAL_WORLD_ID)
        encoded.append(encode(observation))
        world.apply(plan_action(planner, observation, road_map))
    return encoded


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_an_episode_is_a_function_of_scenario_and_seed(scenario):
    assert _observations(scenario, 7, 30) == _observations(scenario, 7, 30)
    assert _observations(scenario, 7, 5) != _observations(scenario, 8, 5)


def test_episode_lasts_its_duration_and_miles_follow_the_ego_path():
    world = MockWorld()
    metrics = run_local_episode(world, ConstantVelocityPlanner(), "cut_in", seed=0)
    scenario = make_scenario("cut_in", 0)
    assert metrics.steps == round(scenario.duration_s / 0.1) == len(metrics.step_latency_ms)
    # constant velocity on the straight: the ego covers speed x duration
    expected_m = scenario.ego_speed0_mps * scenario.duration_s
    assert metrics.miles == pytest.approx(expected_m / 1609.344, rel=1e-6)


def test_miles_driven_sums_segments():
    assert miles_driven(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 1609.344 + 4.0]])) == pytest.approx(1.0 + 5 / 1609.344)
    assert miles_driven(np.zeros((1, 2))) == 0.0


def test_map_message_carries_route_scenario_and_seed():
    world = MockWorld()
    world.reset("crossing", 4, episode_id=2)
    message = world.map_message("w")
    assert message.route == ["E2_in", "E2_x", "E2_out"]
    assert (message.scenario, message.seed, message.episode_id) == ("crossing", 4, 2)
    assert {lane.lane_id for lane in message.lanes} >= {"N_in", "W1_out"}
    assert message.crosswalks


def test_observation_environment_is_per_scenario_and_seed():
    a, b = make_scenario("plain", 1).environment, make_scenario("plain", 2).environment
    assert a != b and abs(a.road_grade_rad) <= 0.04


def test_the_result_aggregates_episodes_in_id_order_with_intervals():
    def episode(episode_id: int, scenario: str, miles: float, front_side_rear: tuple[int, int, int], **rest):
        collisions = dict(zip(CollisionType, front_side_rear, strict=True))
        return EpisodeMetrics(episode_id=episode_id, scenario=scenario, miles=miles, collisions=collisions, **rest)

    episodes = [
        episode(1, "cut_in", 1.5, (0, 1, 0), seed=1, steps=50, step_latency_ms=[4.0]),
        episode(0, "plain", 0.5, (1, 0, 2), seed=0, steps=100, step_latency_ms=[1.0, 2.0, 3.0]),
    ]
    result = EvalResult.build("expert", RunSettings(scenario="all", seed=0, episodes_requested=2), episodes)
    assert [e.episode_id for e in result.episodes] == [0, 1]
    rates = result.collisions_per_1000_miles
    assert [(r.count, r.per_1000_miles) for r in (rates.front, rates.side, rates.rear, rates.total)] == [
        (1, 500.0),
        (1, 500.0),
        (2, 1000.0),
        (4, 2000.0),
    ]
    assert rates.total.ci95_low < 2000.0 < rates.total.ci95_high and rates.total.miles == 2.0
    assert result.latency_ms.p50 == pytest.approx(2.5)
    assert (result.steps, result.miles) == (150, 2.0)
    assert "step_latency_ms" not in result.model_dump()["episodes"][0]


def test_suite_schedule_cycles_scenarios_with_consecutive_seeds():
    schedule = suite_schedule("all", 7, seed=10)
    names = list(SCENARIOS)
    assert schedule == [(names[i % len(names)], 10 + i) for i in range(7)]
    assert suite_schedule("crossing", 2, 3) == [("crossing", 3), ("crossing", 4)]
    with pytest.raises(ValueError, match="unknown scenario"):
        make_scenario("nope", 0)


def test_the_dynamic_ego_moves_by_the_actions_controls_with_the_scenarios_environment():
    from dynamics.state import VehicleState
    from unity_protocol.messages import Controls, Environment, VehicleParams
    from world.ego import DynamicEgo, KinematicEgo

    world, planner = MockWorld(), ConstantVelocityPlanner()
    world.reset("plain", 0, 0)
    action = plan_action(planner, world.observation("t"), world.road_map)
    vehicle = VehicleParams()
    start = VehicleState(speed_mps=10.0)
    flat, uphill = Environment(), Environment(road_grade_rad=0.1)
    coasting = action.model_copy(update={"controls": Controls(drive_force_n=0.0, brake_force_n=0.0, steering_rad=0.0)})
    driving = action.model_copy(
        update={"controls": Controls(drive_force_n=4000.0, brake_force_n=0.0, steering_rad=0.0)}
    )
    dynamic = DynamicEgo(vehicle)
    assert dynamic.step(start, driving, flat, 1.0).speed_mps > 10.0 > dynamic.step(start, coasting, flat, 1.0).speed_mps
    assert dynamic.step(start, coasting, uphill, 1.0).speed_mps < dynamic.step(start, coasting, flat, 1.0).speed_mps
    # the kinematic ego follows the trajectory and ignores both
    kinematic = KinematicEgo(vehicle)
    assert kinematic.step(start, driving, uphill, 1.0) == kinematic.step(start, coasting, flat, 1.0)


@pytest.mark.parametrize("speed_mps", [2.0, 10.0, 25.0])
def test_the_kinematic_ego_steers_with_the_servers_pure_pursuit(speed_mps):
    """One pure pursuit: on a curved plan the kinematic ego turns its wheels to exactly the angle the
    server's controller would command for the same plan and state (the steering rate does not bind here)."""
    from bridge.convert import waypoints
    from dynamics.controller import TrajectoryController
    from dynamics.state import VehicleState
    from unity_protocol.messages import Environment, VehicleParams
    from world.ego import KinematicEgo

    vehicle = VehicleParams()
    start = VehicleState(speed_mps=speed_mps)
    curvature_1pm = 0.02
    s = speed_mps * 0.1 * np.arange(1, 13)
    plan = np.stack(
        [np.sin(curvature_1pm * s) / curvature_1pm, (1 - np.cos(curvature_1pm * s)) / curvature_1pm, curvature_1pm * s],
        axis=1,
    )
    world, planner = MockWorld(), ConstantVelocityPlanner()
    world.reset("plain", 0, 0)
    action = plan_action(planner, world.observation("t"), world.road_map)
    action = action.model_copy(update={"trajectory_world": waypoints(plan), "trajectory_ego": waypoints(plan)})
    commanded = TrajectoryController().compute(plan, start, vehicle, Environment(), 0.1).controls.steering_rad
    assert 0.0 < commanded < vehicle.max_steer_rate_radps * 1.0
    assert KinematicEgo(vehicle).step(start, action, Environment(), 1.0).steering_rad == pytest.approx(
        commanded, abs=1e-12
    )
