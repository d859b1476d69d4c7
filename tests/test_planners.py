"""The rule-based planners on hand-made scenes, and against each other in the local closed loop."""

import numpy as np
import pytest

from model.evaluation.result import CollisionRates
from model.planners.base import Planner, PlanningInput
from model.planners.constant_velocity import ConstantVelocityPlanner
from model.planners.expert import ExpertPlanner
from model.scene import SceneFrame
from unity_protocol.messages import CollisionType
from world.loop import run_local_episode
from world.roads import build_town, column_lanes
from world.scenarios import SCENARIOS
from world.sim import MockWorld

TOWN = build_town()
ROUTE_MAP = TOWN.road_map(column_lanes("E2"))
EGO_Y = -5.25  # centre of lane E2 on the straight before the junction
CAR = np.array([4.5, 1.9])


def _scene(
    ego_speed: float,
    agents: list[tuple[float, float, float, float, float]] = (),
    ego_x: float = -150.0,
    ego_y: float = EGO_Y,
    ego_yaw: float = 0.0,
) -> SceneFrame:
    """Agents as (x, y, yaw, vx, vy), all cars."""
    a = np.array(agents, dtype=np.float64).reshape(-1, 5)
    return SceneFrame(
        ego_xy_m=np.array([ego_x, ego_y]),
        ego_yaw_rad=ego_yaw,
        ego_extent_m=CAR,
        ego_velocity_mps=ego_speed * np.array([np.cos(ego_yaw), np.sin(ego_yaw)]),
        agents_xy_m=a[:, :2],
        agents_yaw_rad=a[:, 2],
        agents_extent_m=np.tile(CAR, (len(a), 1)),
        agents_velocity_mps=a[:, 3:5],
        agents_class=np.zeros(len(a), dtype=np.int64),
        agents_track_id=np.arange(len(a)),
    )


def _first_step_accel(planner: Planner, scene: SceneFrame) -> float:
    """Acceleration implied by the plan's first two waypoints (m/s^2)."""
    (plan,) = planner.plan([PlanningInput(scene, ROUTE_MAP)])
    speed_at_dt = np.linalg.norm(plan[1, :2]) / 0.2
    return (speed_at_dt - scene.ego_speed_mps) / 0.1


def test_both_planners_are_planners_with_batched_output():
    scenes = [PlanningInput(_scene(10.0), ROUTE_MAP), PlanningInput(_scene(5.0, ego_x=-100.0), ROUTE_MAP)]
    for planner in (ExpertPlanner(), ConstantVelocityPlanner()):
        assert isinstance(planner, Planner) and not planner.needs_raster
        assert planner.plan(scenes).shape == (2, 12, 3)
        assert planner.plan([]).shape == (0, 12, 3)


def test_constant_velocity_extrapolates_in_the_ego_frame():
    scene = _scene(0.0, ego_yaw=0.5)
    scene = SceneFrame(**{**scene.__dict__, "ego_velocity_mps": np.array([np.cos(0.6), np.sin(0.6)]) * 10.0})
    (plan,) = ConstantVelocityPlanner().plan([PlanningInput(scene, ROUTE_MAP)])
    t = 0.1 * np.arange(1, 13)
    np.testing.assert_allclose(plan[:, 0], 10.0 * np.cos(0.1) * t)
    np.testing.assert_allclose(plan[:, 1], 10.0 * np.sin(0.1) * t)  # the 0.1 rad of slip stays
    np.testing.assert_allclose(plan[:, 2], 0.0)


def test_expert_follows_the_lane_centre_back_from_an_offset():
    (plan,) = ExpertPlanner().plan([PlanningInput(_scene(10.0, ego_y=EGO_Y + 1.0), ROUTE_MAP)])
    assert np.all(np.diff(plan[:, 0]) > 0)
    lateral = plan[:, 1]  # ego frame: the centre is 1 m to the right
    assert lateral[-1] < lateral[0] < 0 and lateral[-1] > -1.0


def test_expert_cruises_at_the_speed_limit_on_a_free_road():
    assert _first_step_accel(ExpertPlanner(), _scene(13.9)) == pytest.approx(0.0, abs=0.05)
    assert _first_step_accel(ExpertPlanner(), _scene(5.0)) > 1.0


def test_expert_brakes_for_a_stopped_car_ahead_and_ignores_one_in_the_next_lane():
    ahead = [(-150.0 + 25.0, EGO_Y, 0.0, 0.0, 0.0)]
    beside = [(-150.0 + 25.0, EGO_Y + 3.5, 0.0, 0.0, 0.0)]
    assert _first_step_accel(ExpertPlanner(), _scene(12.0, ahead)) < -3.0
    assert _first_step_accel(ExpertPlanner(), _scene(12.0, beside)) > -0.05


def test_expert_yields_to_a_car_that_will_cross_its_lane():
    # 40 m before the side road; a car on it 30 m to the right, northbound at 10 m/s: it crosses in ~3 s.
    crossing = [(1.75, -35.0, np.pi / 2, 0.0, 10.0)]
    leaving = [(1.75, 12.0, np.pi / 2, 0.0, 10.0)]  # already across, driving away
    assert _first_step_accel(ExpertPlanner(), _scene(13.9, crossing, ego_x=-40.0)) < -0.5
    assert _first_step_accel(ExpertPlanner(), _scene(13.9, leaving, ego_x=-40.0)) > -0.05


def test_expert_brakes_for_a_car_cutting_in_beside_it():
    cutting = [(-149.0, EGO_Y + 3.5, -0.1, 13.0, -1.3)]  # alongside, moving right into the ego's lane
    assert _first_step_accel(ExpertPlanner(), _scene(12.0, cutting)) < -3.0


def test_expert_speeds_up_away_from_a_fast_follower():
    follower = [(-150.0 - 40.0, EGO_Y, 0.0, 19.0, 0.0)]
    calm = _first_step_accel(ExpertPlanner(), _scene(9.0))
    escaping = _first_step_accel(ExpertPlanner(), _scene(9.0, follower))
    assert escaping > calm and escaping == pytest.approx(3.0, abs=0.1)


@pytest.mark.parametrize(
    ("scenario", "kind"),
    [
        ("lead_brake", CollisionType.FRONT),
        ("cut_in", CollisionType.SIDE),
        ("crossing", CollisionType.SIDE),
        ("fast_follower", CollisionType.REAR),
    ],
)
def test_each_scenario_provokes_its_collision_type_for_constant_velocity(scenario, kind):
    world, planner = MockWorld(), ConstantVelocityPlanner()
    for seed in range(3):
        metrics = run_local_episode(world, planner, scenario, seed)
        assert metrics.collisions[kind] >= 1, (scenario, seed, metrics.collisions)


@pytest.mark.slow
def test_expert_collides_far_less_than_constant_velocity_over_the_suite():
    """The suite tests collision avoidance: the same seeds, both planners, every scenario."""
    seeds = range(3)
    summaries = {}
    for planner in (ConstantVelocityPlanner(), ExpertPlanner()):
        world = MockWorld()
        episodes = [run_local_episode(world, planner, name, seed) for name in SCENARIOS for seed in seeds]
        summaries[planner.name] = CollisionRates.of(episodes).total
    cv, expert = summaries["constant-velocity"], summaries["expert"]
    assert cv.count >= 12  # each of the 4 provoking scenarios, every seed
    assert expert.count <= 1
    assert cv.per_1000_miles > 10 * max(expert.per_1000_miles, 100.0)
    assert not cv.overlaps(expert)  # 12+ against at most 1 on similar miles: the intervals rank them
    assert expert.miles > 0.8 * cv.miles  # the expert avoids collisions by driving, not by standing still


def test_expert_without_a_route_follows_the_nearest_lane_and_its_successors():
    from dataclasses import replace

    from model.planners.expert import route_lane_indices

    no_route = replace(ROUTE_MAP, route=())
    lanes = route_lane_indices(no_route, np.array([-150.0, EGO_Y + 0.3]))
    assert [no_route.lane_ids[i] for i in lanes] == ["E2_in", "E2_x", "E2_out"]
    with pytest.raises(ValueError, match="has none"):
        route_lane_indices(replace(ROUTE_MAP, route=(), lane_ids=()), np.zeros(2))
