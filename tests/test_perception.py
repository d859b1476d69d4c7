"""Camera perception on the server: the mock world's pixel detections mapped back to the ground and
tracked, compared with the world's truth; and a whole episode planned on the camera over Zenoh."""

import numpy as np

from bcssn_sim.run.worlds import run_episodes
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from model.planners.constant_velocity import ConstantVelocityPlanner
from model.planners.registry import make_planner
from server.perception import CameraTracker, fit_track
from server.server import Server
from server.settings import ServerSettings
from unity_protocol.messages import CollisionType, WorldHello
from world.camera import CameraConfig
from world.loop import plan_action
from world.sim import MockWorld


def tracked_errors(noise_px: float, steps: int = 40) -> tuple[list[float], list[float], list[float]]:
    """(position error m, speed error m/s, true range m) of tracked agents over the steps of an episode."""
    world = MockWorld(camera=CameraConfig(pixel_noise_px=noise_px))
    world.reset("plain", 3, 0)
    tracker, position_errors, speed_errors, ranges = CameraTracker(), [], [], []
    for step in range(steps):
        observation = world.observation("t")
        truth = {a.track_id: a for a in observation.agents}
        for box in tracker.agents(observation.camera, observation.sim_time_s):
            true = truth[box.track_id]
            if step >= 10:  # once a full second of history exists
                position_errors.append(float(np.hypot(box.x_m - true.x_m, box.y_m - true.y_m)))
                speed_errors.append(float(np.hypot(box.vx_mps - true.vx_mps, box.vy_mps - true.vy_mps)))
                ranges.append(float(np.hypot(true.x_m - observation.ego.x_m, true.y_m - observation.ego.y_m)))
        world.apply(plan_action(ConstantVelocityPlanner(), observation, world.road_map))
    return position_errors, speed_errors, ranges


def test_noise_free_tracks_recover_positions_and_velocities():
    position, speed, _ = tracked_errors(0.0)
    assert len(position) > 50
    assert max(position) < 0.05  # the line fit of an accelerating car lags by a few cm at most
    assert np.median(speed) < 0.2


def test_one_pixel_noise_is_smoothed_to_usable_velocities_near_the_ego():
    position, speed, ranges = tracked_errors(1.0)
    near = np.array(ranges) < 35.0
    assert near.sum() > 20
    assert np.median(np.array(position)[near]) < 0.5
    # differencing two frames would give several m/s here; the 1 s fit stays near walking pace
    assert np.median(np.array(speed)[near]) < 1.5


def test_a_track_seen_too_briefly_is_reported_at_rest():
    position, velocity = fit_track([(0.0, np.array([1.0, 2.0])), (0.1, np.array([2.0, 2.0]))], min_points=3)
    assert position.tolist() == [2.0, 2.0] and velocity.tolist() == [0.0, 0.0]


def test_an_episode_planned_on_the_camera_through_the_server():
    endpoint = free_endpoint()
    settings = ServerSettings(listen=[endpoint], planner="expert")
    with Server(settings, make_planner("expert")) as server:
        world = MockWorld(camera=CameraConfig(pixel_noise_px=1.0))
        with WorldClient(WorldHello(world_id="cam", perception="camera"), connect=[endpoint]) as client:
            (metrics,) = run_episodes(client, world, [("lead_brake", 4)], progress=False)
        assert server.batch_sizes and sum(server.batch_sizes) == metrics.steps
    assert metrics.miles > 0.05  # it drove rather than stopping for phantom movers
    assert metrics.collisions[CollisionType.FRONT] == 0  # the braking lead car was seen through the camera in time
