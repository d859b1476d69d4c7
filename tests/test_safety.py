"""The safety layer on crafted scenes: a plan into a stopped car is replaced and the ego stops before it;
a safe plan passes untouched; a plan past the steering limit is replaced; a fast car closing from behind
gets the plan sped up along its path, never braked and never into the car ahead; and in closed loop, the
fast-follower episodes where the layer was rear-ended on 100 held-out miles."""

from dataclasses import replace

import numpy as np
import pytest
from child_processes import demo_command

from model.evaluation.episodes import EpisodeMetrics
from model.planners.base import Planner, PlanningInput
from model.planners.constant_velocity import ConstantVelocityPlanner
from model.planners.expert import ExpertPlanner
from model.planners.prediction import lane_following_idm
from model.planners.safety import SafetyConfig, SafetyLayer, VehicleLimits, _overlap, check_plan
from model.scene import RoadMap, SceneFrame, ego_to_world
from unity_protocol.messages import Action, Observation, VehicleParams

EGO_EXTENT = np.array([4.5, 1.9])


def straight_road() -> RoadMap:
    x = np.array([-50.0, 500.0])
    return RoadMap(
        lane_ids=("a",),
        centerlines=(np.stack([x, [0.0, 0.0]], 1),),
        left_boundaries=(np.stack([x, [1.75, 1.75]], 1),),
        right_boundaries=(np.stack([x, [-1.75, -1.75]], 1),),
        successors=((),),
        speed_limits_mps=(13.9,),
        route=("a",),
    )


def scene(ego_x_m: float, speed_mps: float, agents_x_m: list[float] = (), agent_speed_mps: float = 0.0) -> SceneFrame:
    n = len(agents_x_m)
    return SceneFrame(
        ego_xy_m=np.array([ego_x_m, 0.0]),
        ego_yaw_rad=0.0,
        ego_extent_m=EGO_EXTENT,
        ego_velocity_mps=np.array([speed_mps, 0.0]),
        agents_xy_m=np.stack([np.asarray(agents_x_m, float), np.zeros(n)], 1).reshape(n, 2),
        agents_yaw_rad=np.zeros(n),
        agents_extent_m=np.tile(EGO_EXTENT, (n, 1)),
        agents_velocity_mps=np.tile([agent_speed_mps, 0.0], (n, 1)),
        agents_class=np.zeros(n, dtype=np.int64),
        agents_track_id=np.arange(n),
    )


def test_a_plan_into_a_stopped_car_is_replaced_and_the_ego_stops_before_it():
    layer, road, car_x = SafetyLayer(ConstantVelocityPlanner()), straight_road(), 40.0
    x, speed = 0.0, 12.0
    decisions = []
    for _ in range(150):  # 15 s: drive on the layer's plans, as a kinematic world would
        plan = layer.plan([PlanningInput(scene(x, speed, [car_x]), road)])[0]
        decisions.append(layer.last_decisions[0])
        new_x = float(ego_to_world(plan[:1, :2], np.array([x, 0.0]), 0.0)[0, 0])
        speed, x = (new_x - x) / 0.1, new_x
        assert not _overlap(
            np.array([x, 0.0]), np.array(0.0), EGO_EXTENT, np.array([car_x, 0.0]), np.array(0.0), EGO_EXTENT
        ), f"the ego hit the stopped car at x = {x:.2f} m"
    gap_m = car_x - x - EGO_EXTENT[0]
    assert speed < 0.5 and gap_m > 0.3, (speed, gap_m)  # stopped short of the car by more than the margin
    replaced = [d for d in decisions if d.intervened]
    assert replaced and replaced[0].reason == "collision" and replaced[0].ttc_s is not None
    assert replaced[0].checks == ("collision",)
    assert 1.0 < replaced[0].ttc_s <= 3.0  # first flagged when constant speed would hit within the horizon


def test_a_safe_plan_passes_untouched():
    item = PlanningInput(scene(0.0, 10.0, [80.0], agent_speed_mps=10.0), straight_road())
    expert = ExpertPlanner().plan([item])
    layer = SafetyLayer(ExpertPlanner())
    np.testing.assert_array_equal(layer.plan([item]), expert)
    assert layer.last_decisions[0].action == "passed"


def test_a_plan_past_the_steering_limit_is_replaced():
    t = 0.1 * np.arange(1, 13)
    radius = 2.0  # curvature 0.5 1/m: twice tan(0.6 rad) / 2.8 m, what the default vehicle can steer
    theta = 10.0 * t / radius
    plan = np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta)), theta], 1)
    decision = check_plan(plan, PlanningInput(scene(0.0, 10.0), straight_road()), SafetyConfig())
    assert decision.intervened and decision.reason.startswith("infeasible: curvature"), decision
    assert decision.checks == ("infeasible",)


def arc_plan(radius_m: float, speed_mps: float) -> np.ndarray:
    """(12, 3) ego-frame plan along a circle of ``radius_m`` to the left at ``speed_mps``."""
    theta = speed_mps * 0.1 * np.arange(1, 13) / radius_m
    return np.stack([radius_m * np.sin(theta), radius_m * (1 - np.cos(theta)), theta], 1)


TRUCK = VehicleParams(
    mass_kg=12000.0,
    length_m=10.0,
    width_m=2.5,
    wheelbase_m=6.0,
    cg_to_rear_axle_m=2.5,
    max_steer_rad=0.5,
    max_drive_force_n=40000.0,
    max_brake_force_n=80000.0,
)


def test_the_feasibility_check_takes_the_worlds_own_vehicle():
    # Curvature 1/7 m: the default car steers tan(0.6) / 2.8 m = 0.24 1/m, this truck tan(0.5) / 6 m = 0.09.
    plan, config = arc_plan(7.0, 4.0), SafetyConfig()
    car = check_plan(plan, PlanningInput(scene(0.0, 4.0), straight_road(), vehicle=VehicleParams()), config)
    truck = check_plan(plan, PlanningInput(scene(0.0, 4.0), straight_road(), vehicle=TRUCK), config)
    assert not car.intervened, car
    assert truck.intervened and truck.reason.startswith("infeasible: curvature"), truck


def test_the_servers_pipeline_hands_the_layer_the_vehicle_of_the_worlds_hello():
    from server.pipeline import PlanningPipeline, StepRequest
    from unity_protocol.messages import EgoState, Observation
    from world.probe import probe_map

    class Arc:  # a planner that always turns on a 7 m circle
        name, needs_raster = "arc", False

        def plan(self, batch: list[PlanningInput]) -> np.ndarray:
            return np.stack([arc_plan(7.0, 4.0)] * len(batch))

    from bridge.convert import road_map_from_message

    road_map = road_map_from_message(probe_map("w"))
    observation = Observation(
        world_id="w",
        episode_id=0,
        step=0,
        sim_time_s=0.0,
        ego=EgoState(x_m=0.0, y_m=0.0, yaw_rad=0.0, vx_mps=4.0, vy_mps=0.0),
    )
    pipeline = PlanningPipeline(SafetyLayer(Arc()))
    verdicts = [
        pipeline.plan_batch([StepRequest(observation, road_map, vehicle)])[0].action.safety
        for vehicle in (VehicleParams(), TRUCK)
    ]
    assert verdicts[0].action == "passed", verdicts[0]
    assert verdicts[1].action == "replaced" and verdicts[1].reason.startswith("infeasible: curvature"), verdicts[1]


def test_a_car_running_up_to_a_queue_is_predicted_to_brake():
    # The lead drives at the ego's 10 m/s, 6 m ahead; 25 m beyond it a car stands. At constant velocity the
    # lead drives on (and through the standing car), and the standing car is out of the ego's 3 s reach: a
    # plan at 10 m/s looks safe. With IDM the lead brakes for the queue, and that plan runs into it.
    lead_x, standing_x = 4.5 + 6.0, 4.5 + 6.0 + 4.5 + 25.0
    queue = scene(0.0, 10.0, [lead_x, standing_x])
    queue = replace(queue, agents_velocity_mps=np.array([[10.0, 0.0], [0.0, 0.0]]))
    plan = ConstantVelocityPlanner().plan([PlanningInput(queue, straight_road())])[0]
    config = SafetyConfig()
    no_queue = check_plan(
        plan, PlanningInput(scene(0.0, 10.0, [lead_x], agent_speed_mps=10.0), straight_road()), config
    )
    assert not no_queue.intervened, no_queue
    decision = check_plan(plan, PlanningInput(queue, straight_road()), config)
    assert decision.intervened and decision.reason == "collision", decision
    assert decision.ttc_s is not None and decision.ttc_s < 3.0


def test_lane_following_idm_keeps_a_free_agent_on_its_curving_lane():
    # A quarter circle of radius 30 m; an agent on it at 10 m/s, nobody ahead: IDM keeps its speed along the lane.
    angles = np.linspace(0.0, np.pi / 2, 200)
    centre = np.stack([30.0 * np.sin(angles), 30.0 * (1 - np.cos(angles))], 1)
    road = RoadMap(
        lane_ids=("c",),
        centerlines=(centre,),
        left_boundaries=(centre,),
        right_boundaries=(centre,),
        successors=((),),
        speed_limits_mps=(10.0,),
        route=("c",),
    )
    agent = scene(-50.0, 0.0, [0.0], agent_speed_mps=10.0)
    times = 0.1 * np.arange(1, 31)
    predicted = lane_following_idm(agent, road, times)
    radius = np.linalg.norm(predicted.xy_m[:, 0] - np.array([0.0, 30.0]), axis=1)
    np.testing.assert_allclose(radius, 30.0, atol=0.05)  # on the lane, not on the tangent
    arc_m = 30.0 * np.arctan2(predicted.xy_m[-1, 0, 0], 30.0 - predicted.xy_m[-1, 0, 1])
    assert abs(arc_m - 30.0) < 0.5, arc_m  # 3 s at 10 m/s


def test_the_server_says_in_each_action_what_the_layer_did(tmp_path):
    from bridge.client import WorldClient
    from bridge.endpoints import free_endpoint
    from model.planners.registry import make_planner
    from server.server import Server
    from server.settings import ServerSettings
    from unity_protocol.messages import AgentBox, EgoState, Observation, WorldHello
    from world.probe import probe_map

    endpoint = free_endpoint()
    planner = make_planner("constant-velocity", safety=True)
    assert planner.name == "constant-velocity+safety"
    with (
        Server(ServerSettings(listen=[endpoint]), planner),
        WorldClient(WorldHello(world_id="careful"), connect=[endpoint]) as world,
    ):
        world.send_map(probe_map("careful"))
        verdicts = []
        for gap_m in (200.0, 15.0):  # a stopped car far ahead, then close ahead
            observation = Observation(
                world_id="careful",
                episode_id=0,
                step=len(verdicts),
                sim_time_s=0.0,
                ego=EgoState(x_m=0.0, y_m=0.0, yaw_rad=0.0, vx_mps=12.0, vy_mps=0.0),
                agents=[AgentBox(track_id=1, x_m=gap_m, y_m=0.0, yaw_rad=0.0, length_m=4.5, width_m=1.9)],
            )
            verdicts.append(world.step(observation))
    assert verdicts[0].safety.action == "passed" and verdicts[0].controls.brake_force_n == 0.0
    assert verdicts[1].safety.action == "replaced" and verdicts[1].safety.reason == "collision"
    assert verdicts[1].controls.brake_force_n > 0.0


@pytest.mark.slow
def test_demo_with_safety_counts_the_interventions_per_1000_miles(tmp_path):
    import json
    import subprocess

    path = tmp_path / "result.json"
    flags = ["--safety", "--worlds", "1", "--no-record", "--json", str(path)]
    done = subprocess.run(
        demo_command("constant-velocity", "lead_brake", 2, *flags),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(path.read_text())
    assert result["planner"] == "constant-velocity+safety" and result["safety_layer"] is True
    assert sum(e["interventions"] for e in result["episodes"]) == result["interventions_per_1000_miles"]["count"] > 0
    # the server's count by check covers every replaced plan (one that was also sped up counts twice)
    by_check = result["interventions_by_check"]
    assert set(by_check) <= {"collision", "infeasible", "retimed", "escape"} and by_check.get("collision", 0) > 0
    assert sum(by_check.values()) >= result["interventions_per_1000_miles"]["count"]
    assert result["collisions_per_1000_miles"]["total"]["count"] == 0, "constant velocity alone hits the braking lead"


def straight_plan(speed0_mps: float, accel_mps2: float) -> np.ndarray:
    """(12, 3) straight ahead from ``speed0_mps`` at constant ``accel_mps2`` (stopping at 0)."""
    t = 0.1 * np.arange(1, 13)
    speed = np.maximum(speed0_mps + accel_mps2 * t, 0.0)
    x = np.cumsum(0.5 * (np.concatenate([[speed0_mps], speed[:-1]]) + speed) * 0.1)
    return np.stack([x, np.zeros(12), np.zeros(12)], 1)


def fixed_planner(plan: np.ndarray) -> Planner:
    """A planner that always returns ``plan``."""
    return type("Fixed", (), {"name": "fixed", "needs_raster": False, "plan": lambda self, b: plan[None]})()


def test_a_plan_at_a_speed_a_little_off_the_egos_passes_and_sustained_demands_past_the_limits_do_not():
    # A raster network cannot see the ego's speed: a plan at 10 m/s for an ego at 8.5 m/s is what it gives,
    # and a controller absorbs it. 8 m/s^2 of drive or 15 m/s^2 of braking for 1.2 s no car has.
    config, item = SafetyConfig(), PlanningInput(scene(0.0, 8.5), straight_road(), vehicle=VehicleParams())
    assert not check_plan(straight_plan(10.0, 0.0), item, config).intervened
    pushed = check_plan(straight_plan(8.5, 8.0), item, config)
    assert pushed.intervened and pushed.reason.startswith("infeasible: acceleration"), pushed
    braked = check_plan(straight_plan(8.5, -15.0), item, config)
    assert braked.intervened and braked.reason.startswith("infeasible: braking"), braked


def test_a_plan_a_little_beyond_full_drive_is_retimed_along_its_path_not_braked():
    """Found in a 100-mile eval (fast_follower seed 89): from 7.2 m/s at the start, with a fast car closing from
    behind, BCSSN's plans asked 1-4 m more than full drive reaches in 1.2 s; the layer replaced the first 11 by
    the expert's plan, which gathers speed at IDM's 3.0 m/s^2, and the follower ran into the ego. A plan beyond
    the vehicle's reach keeps its path and is driven at full drive instead, where that is collision-free."""
    vehicle = VehicleParams()
    layer, item = (
        SafetyLayer(ConstantVelocityPlanner()),
        PlanningInput(scene(0.0, 9.0), straight_road(), vehicle=vehicle),
    )
    beyond = straight_plan(12.0, 0.0)  # 3 m/s faster than the ego at once: beyond what full drive reaches
    assert check_plan(beyond, item, SafetyConfig()).reason.startswith("infeasible: acceleration")
    layer.inner = fixed_planner(beyond)
    (plan,) = layer.plan([item])
    decision = layer.last_decisions[0]
    assert decision.intervened and decision.reason.endswith("retimed to the vehicle's reach"), decision
    assert decision.checks == ("retimed",)
    assert not check_plan(plan, item, SafetyConfig()).intervened  # what it drives is feasible and free
    np.testing.assert_allclose(plan[:, 1:], 0.0, atol=1e-9)  # the plan's own path (straight ahead)
    t = 0.1 * np.arange(1, 13)
    full_drive_x = 9.0 * t + 0.5 * VehicleLimits.of(vehicle).max_accel_mps2 * t**2
    np.testing.assert_allclose(plan[:, 0], np.minimum(beyond[:, 0], full_drive_x), rtol=1e-9)  # no braking


def test_a_fast_car_closing_from_behind_gets_the_plan_sped_up_along_its_path_never_braked():
    # The ego at 7 m/s; 30 m behind, a car at 16 m/s in its lane: 2.8 s to collision if the ego keeps its speed.
    vehicle = VehicleParams()
    item = PlanningInput(scene(0.0, 7.0, [-30.0], agent_speed_mps=16.0), straight_road(), vehicle=vehicle)
    steady = straight_plan(7.0, 0.0)
    assert not check_plan(steady, item, SafetyConfig()).intervened  # nothing ahead: the plan alone passes
    layer = SafetyLayer(fixed_planner(steady))
    (plan,) = layer.plan([item])
    decision = layer.last_decisions[0]
    assert decision.intervened and "from behind" in decision.reason and decision.checks == ("escape",), decision
    assert decision.ttc_s is not None and 2.5 < decision.ttc_s < 3.0
    assert not check_plan(plan, item, SafetyConfig()).intervened
    np.testing.assert_allclose(plan[:, 1:], 0.0, atol=1e-9)  # the plan's own path
    assert (plan[:, 0] >= steady[:, 0] - 1e-9).all()  # never behind the plan it replaces
    t = 0.1 * np.arange(1, 13)
    full_drive_x = 7.0 * t + 0.5 * VehicleLimits.of(vehicle).max_accel_mps2 * t**2
    np.testing.assert_allclose(plan[:, 0], full_drive_x, atol=0.01)  # full drive (the limit is 13.9 m/s)


def test_the_escape_from_behind_is_never_taken_into_the_car_ahead():
    # As above, with a car 14 m ahead at the ego's 7 m/s: the steady plan keeps its gap, full drive would not.
    ahead_and_behind = replace(scene(0.0, 7.0, [14.0, -30.0]), agents_velocity_mps=np.array([[7.0, 0.0], [16.0, 0.0]]))
    item = PlanningInput(ahead_and_behind, straight_road(), vehicle=VehicleParams())
    steady = straight_plan(7.0, 0.0)
    layer = SafetyLayer(fixed_planner(steady))
    np.testing.assert_array_equal(layer.plan([item])[0], steady)
    assert layer.last_decisions[0].action == "passed", layer.last_decisions[0]


def test_a_plan_already_faster_than_the_escape_passes_untouched():
    item = PlanningInput(scene(0.0, 7.0, [-30.0], agent_speed_mps=16.0), straight_road(), vehicle=VehicleParams())
    brisk = straight_plan(7.0, 3.9)
    layer = SafetyLayer(fixed_planner(brisk))
    np.testing.assert_array_equal(layer.plan([item])[0], brisk)
    assert layer.last_decisions[0].action == "passed", layer.last_decisions[0]


def drive_dynamic_episode(planner: Planner, episode_id: int) -> EpisodeMetrics:
    """Episode ``episode_id`` of the suite (seed 0) in this process as ``eval`` drives it: the dynamic ego on
    the controls of the server's pipeline."""
    from bridge.convert import road_map_from_message
    from dynamics import ControllerMemory
    from server.pipeline import PlanningPipeline, StepRequest
    from unity_protocol.messages import WorldHello
    from world.ego import DynamicEgo
    from world.loop import LOCAL_WORLD_ID, run_episode
    from world.scenarios import episode_spec
    from world.sim import MockWorld

    vehicle = WorldHello(world_id=LOCAL_WORLD_ID).vehicle
    world = MockWorld(ego_model=DynamicEgo(vehicle))
    world.reset(*episode_spec("all", 0, episode_id), episode_id)
    road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))
    pipeline, memory = PlanningPipeline(planner), [ControllerMemory()]

    def act(observation: Observation) -> Action:
        (result,) = pipeline.plan_batch([StepRequest(observation, road_map, vehicle, memory[0])])
        memory[0] = result.controller_memory
        return result.action

    return run_episode(world, LOCAL_WORLD_ID, act)


@pytest.mark.slow
def test_bcssn_with_the_layer_escapes_the_fast_followers_of_the_100_mile_eval():
    """The five rear collisions of BCSSN + safety on 100 held-out miles (fast_follower, episodes 174, 204, 209,
    584, 809 of the suite): the layer's feasible plans gathered speed more slowly than bare BCSSN's over-fast
    ones (bare BCSSN hits 584 and 809 too). With the escape from behind, none ends in a collision."""
    from model.planners.registry import make_planner
    from world.scenarios import episode_spec

    planner = make_planner("bcssn", safety=True)
    for episode_id in (174, 204, 209, 584, 809):
        assert episode_spec("all", 0, episode_id)[0] == "fast_follower"
        metrics = drive_dynamic_episode(planner, episode_id)
        assert sum(metrics.collisions.values()) == 0, (episode_id, metrics.collisions)
