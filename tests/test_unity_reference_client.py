"""The Unity reference client (bridge.unity_client) against a real server over Zenoh on loopback:
a full episode driven in Unity's frame, the brake fallback when the server goes away, and the
conversions checked against the same known values as the C# tests (FrameConversionTests)."""

import numpy as np
import pytest

from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.unity_client import (
    UnityAgent,
    UnityBody,
    UnityLane,
    UnityReferenceClient,
    ego_state,
    lane,
    unity_yaw_rotation,
    wheel_command,
)
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings
from unity_protocol.messages import AgentLabel, Controls, EpisodeEnd, WorldHello

DT_S = 0.1


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


def serve(endpoint: str) -> Server:
    return Server(ServerSettings(listen=[endpoint], planner="constant-velocity"), make_planner("constant-velocity"))


def unity_world(endpoint: str, world_id: str, **timeouts: float) -> UnityReferenceClient:
    client = WorldClient(WorldHello(world_id=world_id, world_name="unity-reference"), connect=[endpoint], **timeouts)
    ego = UnityBody(position=np.array([0.0, 0.5, 0.0]), velocity=np.array([0.0, 0.0, 10.0]))
    return UnityReferenceClient(client, ego)


def straight_road() -> list[UnityLane]:
    """One lane along Unity +Z (the planner's +x), centred on Unity x = 0."""
    return [UnityLane(lane_id="main", centerline=np.array([[0.0, 0.0, -50.0], [0.0, 0.0, 800.0]]))]


def test_a_full_episode_in_unity_frame(endpoint):
    lead_car = UnityAgent(
        UnityBody(position=np.array([0.0, 0.5, 60.0]), velocity=np.array([0.0, 0.0, 8.0])),
        track_id=1,
        length_m=4.5,
        width_m=1.9,
        label=AgentLabel.CAR,
    )
    steps = 60
    with serve(endpoint) as server:
        world = unity_world(endpoint, "unity-ref")
        with world.client:
            road = world.send_map(straight_road(), route=["main"])
            assert road.lanes[0].left_boundary[0] == pytest.approx((-50.0, 1.75)), "Unity -X is the planner's left"
            for step in range(steps):
                lead_car.body.position = lead_car.body.position + DT_S * lead_car.body.velocity
                action = world.step([lead_car], DT_S)
                assert action.step == step and action.world_id == "unity-ref"
            miles = float(world.ego.position[2]) / 1609.344
            world.client.end_episode(
                EpisodeEnd(
                    world_id="unity-ref", episode_id=0, scenario="unity-straight", seed=0, steps=steps, miles=miles
                )
            )
            assert server.worlds.get("unity-ref").steps == steps
        assert server.stats().steps_by_world == {"unity-ref": steps}
    assert world.fallbacks == 0
    # constant velocity at 10 m/s along Unity +Z for 6 s, in the lane, heading unchanged
    assert world.ego.position[2] == pytest.approx(10.0 * DT_S * steps, rel=0.02)
    assert world.ego.position[0] == pytest.approx(0.0, abs=0.05)
    assert world.ego.position[1] == pytest.approx(0.5)
    assert world.forward_unity() == pytest.approx([0.0, 0.0, 1.0], abs=1e-6)
    assert world.ego.velocity == pytest.approx([0.0, 0.0, 10.0], abs=0.2)


def test_the_client_brakes_to_a_stop_when_the_server_is_gone(endpoint):
    world = unity_world(endpoint, "unity-orphan", query_timeout_s=0.5, reconnect_deadline_s=1.0)
    with serve(endpoint):
        world.client.connect()
        world.send_map(straight_road(), route=["main"])
        assert world.step([]).controls.brake_force_n < 1.0
    try:
        action = world.step([])
        assert world.fallbacks == 1
        full_brake = Controls(drive_force_n=0.0, brake_force_n=world.vehicle.max_brake_force_n, steering_rad=0.0)
        assert action.controls == full_brake
        travelled = [w.x_m for w in action.trajectory_ego]
        assert travelled == sorted(travelled) and travelled[-1] == pytest.approx(10.0**2 / (2 * 13000.0 / 1500.0))
    finally:
        world.client.close()


def test_conversions_match_the_csharp_known_values():
    # FrameConversionTests.EgoStateFromAUnityBody
    body = UnityBody(
        position=np.array([2.0, 0.5, 10.0]),
        rotation_xyzw=unity_yaw_rotation(-0.3),
        velocity=np.array([-1.0, 0.0, 5.0]),
        angular_velocity=np.array([0.0, -0.2, 0.0]),
    )
    ego = ego_state(body, 4.6, 1.8, -10.0)
    assert (ego.x_m, ego.y_m, ego.z_m) == pytest.approx((10.0, -2.0, 0.5))
    assert ego.yaw_rad == pytest.approx(0.3)
    assert (ego.vx_mps, ego.vy_mps) == pytest.approx((5.0, 1.0))
    assert ego.yaw_rate_radps == pytest.approx(0.2)
    assert ego.steering_rad == pytest.approx(np.radians(10.0))
    # FrameConversionTests.ControlsBecomeWheelTorquesAndSteerAngle
    controls = Controls(drive_force_n=2000.0, brake_force_n=8000.0, steering_rad=0.1)
    assert wheel_command(controls, 0.35, 2, 4) == pytest.approx((350.0, 700.0, -np.degrees(0.1)))
    # SceneGeometryTests.BoundariesFollowTheDrivingDirection, driving along planner +y = Unity -X
    side = lane(UnityLane(lane_id="l", centerline=np.array([[0.0, 0.0, 0.0], [-10.0, 0.0, 0.0]]), width_m=2.0))
    assert side.left_boundary[0] == pytest.approx((-1.0, 0.0)) and side.right_boundary[0] == pytest.approx((1.0, 0.0))
