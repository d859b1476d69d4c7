"""The vectorized planner: polylines from SceneFrame / RoadMap, the network, ONNX parity, NetworkPlanner."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from model.data.vectorize import MAX_AGENTS, NUM_POLYLINES, POINTS_PER_POLYLINE, POLYLINE_TYPES, world_polylines
from model.networks import create_network
from model.networks.checkpoint import read_checkpoint_info, save_checkpoint
from model.networks.onnx_export import export_onnx, onnx_cache_path, onnx_max_abs_error
from model.networks.vectorized import POINT_FEATURES, ego_frame_features, scene_inputs
from model.planners.base import Planner, PlanningInput, planning_input
from model.planners.learned import NetworkPlanner
from model.planners.runtime import PlannerRuntime
from model.scene import EMPTY_MAP, RoadMap, SceneFrame, world_to_ego

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = dict(dim=32, local_layers=2, heads=2)


def straight_road() -> RoadMap:
    x = np.linspace(-100.0, 100.0, 41)
    line = lambda y: np.stack([x, np.full_like(x, y)], axis=1)  # noqa: E731
    return RoadMap(
        lane_ids=("a",),
        centerlines=(line(0.0),),
        left_boundaries=(line(1.75),),
        right_boundaries=(line(-1.75),),
        successors=((),),
        speed_limits_mps=(13.0,),
        crosswalks=(np.array([[20.0, -3.0], [24.0, -3.0], [24.0, 3.0], [20.0, 3.0]]),),
    )


def scene(ego_xy=(10.0, 2.0), ego_yaw=0.3, agents_xy=((30.0, 2.0), (500.0, 0.0))) -> SceneFrame:
    agents = np.array(agents_xy, dtype=np.float64)
    return SceneFrame(
        ego_xy_m=np.array(ego_xy),
        ego_yaw_rad=ego_yaw,
        ego_extent_m=np.array([4.5, 1.9]),
        ego_velocity_mps=np.array([5.0 * np.cos(ego_yaw), 5.0 * np.sin(ego_yaw)]),
        agents_xy_m=agents,
        agents_yaw_rad=np.zeros(len(agents)),
        agents_extent_m=np.tile([4.0, 1.8], (len(agents), 1)),
        agents_velocity_mps=np.tile([8.0, 0.0], (len(agents), 1)),
        agents_class=np.array([1, 3]),
        agents_track_id=np.arange(len(agents)),
    )


def test_polylines_select_the_near_agents_and_map_with_their_types() -> None:
    frame, road_map = scene(), straight_road()
    polylines = world_polylines(frame, road_map, frame.ego_xy_m)
    assert polylines.points.shape == (NUM_POLYLINES, POINTS_PER_POLYLINE, 6)
    assert polylines.point_mask[:MAX_AGENTS].sum(axis=1).tolist()[:2] == [POINTS_PER_POLYLINE, 0]  # 500 m away: out
    truck = polylines.static[0, : len(POLYLINE_TYPES)]
    assert POLYLINE_TYPES[int(np.argmax(truck))] == "truck" and np.allclose(polylines.static[0, -2:], [4.0, 1.8])
    # Constant-velocity history: 8 m/s along +x, so the point k steps back is 0.8 k m behind.
    assert np.allclose(polylines.points[0, :, 0], 20.0 - 0.8 * np.arange(POINTS_PER_POLYLINE))
    map_types = {
        POLYLINE_TYPES[int(np.argmax(row[: len(POLYLINE_TYPES)]))]
        for row, valid in zip(polylines.static[MAX_AGENTS:], polylines.point_mask[MAX_AGENTS:, 0], strict=True)
        if valid
    }
    assert map_types == {"centerline", "left_boundary", "right_boundary", "crosswalk"}
    near = polylines.points[MAX_AGENTS:][polylines.point_mask[MAX_AGENTS:] > 0][:, :2] + frame.ego_xy_m
    assert np.hypot(*(near - frame.ego_xy_m).T).min() < 3.0 and np.abs(near[:, 1]).max() <= 3.0 + 1e-9


def test_ego_frame_features_match_world_to_ego() -> None:
    frame, road_map = scene(), straight_road()
    features, point_mask, polyline_mask = scene_inputs([frame], [road_map])
    assert features.shape == (1, 1 + NUM_POLYLINES, POINTS_PER_POLYLINE, POINT_FEATURES)
    assert polyline_mask[0, 0] == 1 and polyline_mask[0, 1] == 1 and polyline_mask[0, 2] == 0
    expected = world_to_ego(np.array([30.0, 2.0]), frame.ego_xy_m, frame.ego_yaw_rad)
    np.testing.assert_allclose(features[0, 1, 0, :2].numpy(), expected, atol=1e-5)
    # The ego row: at the origin, heading +x, speed 5 m/s forward, history behind it.
    np.testing.assert_allclose(
        features[0, 0, :, :6].numpy()[[0, 3]], [[0, 0, 1, 0, 5, 0], [-1.5, 0, 1, 0, 5, 0]], atol=1e-5
    )


def test_the_ego_is_seen_by_its_speed_along_its_heading_not_by_its_sideways_motion() -> None:
    """The ego's sideways velocity (slip while steering, the lateral part of a finite-difference velocity)
    is a copycat shortcut: on 12 perturbed expert episodes (seeds 1000-1011) it explains 44 % of the
    variance of the logged lateral end point at 1.2 s against 13 % for the lane offset and heading together,
    and given it the offset's coefficient has the wrong sign (bench/lane_signal.py; less on the table's 150
    episodes, see results/table1-reading.md).
    A network that reads it continues its current motion instead of reading the lane: after a push, or in
    the lane-keeping probe, that motion is straight ahead. So the ego's row carries only its speed along
    its heading (and the history that speed draws), on the server as in training."""
    frame = scene(ego_yaw=0.3)
    heading = np.array([np.cos(0.3), np.sin(0.3)])
    sliding = replace(frame, ego_velocity_mps=frame.ego_velocity_mps + 0.8 * np.array([-heading[1], heading[0]]))
    straight, slid = (scene_inputs([f], [straight_road()])[0] for f in (frame, sliding))
    torch.testing.assert_close(slid, straight)
    np.testing.assert_allclose(straight[0, 0, 0, 4:6].numpy(), [5.0, 0.0], atol=1e-5)  # speed along the heading


def test_ego_frame_features_carry_gradients_to_the_ego_pose() -> None:
    polylines = world_polylines(scene(), straight_road(), np.zeros(2))
    as_batch = lambda a: torch.from_numpy(a)[None]  # noqa: E731
    pose = torch.tensor([[1.0, 2.0]], requires_grad=True)
    yaw = torch.tensor([0.2], requires_grad=True)
    features, _, _ = ego_frame_features(
        as_batch(polylines.points),
        as_batch(polylines.point_mask),
        as_batch(polylines.static),
        pose,
        yaw,
        torch.tensor([5.0]),
        torch.tensor([[4.5, 1.9]]),
    )
    features[..., :2].sum().backward()
    assert pose.grad.abs().sum() > 0 and yaw.grad.abs().sum() > 0


def test_padding_does_not_change_the_plan() -> None:
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL).eval()
    features, point_mask, polyline_mask = scene_inputs([scene()], [straight_road()])
    noisy = features.clone()
    noisy[point_mask == 0] = torch.randn(int((point_mask == 0).sum()), POINT_FEATURES) * 100
    with torch.no_grad():
        np.testing.assert_allclose(
            model(noisy, point_mask, polyline_mask), model(features, point_mask, polyline_mask), atol=1e-5
        )


def test_onnx_export_matches_torch(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL)
    path = export_onnx(model, tmp_path / "vectorized.onnx", {"network": "vectorized"})
    assert onnx_max_abs_error(model, path, batch=3) < 1e-4  # exported at batch 2: the batch is dynamic


@pytest.mark.parametrize("backend", ["onnxruntime", "torch"])
def test_network_planner_plans_from_the_scene_without_a_raster(tmp_path: Path, backend: str) -> None:
    runtime = PlannerRuntime(cache_dir=tmp_path / "cache")
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL)
    checkpoint = tmp_path / "vectorized.safetensors"
    save_checkpoint(checkpoint, model, "vectorized", {})
    assert read_checkpoint_info(checkpoint).metadata["input"]["polylines"] == 1 + NUM_POLYLINES
    # ONNX: the CPU default
    planner = NetworkPlanner(checkpoint, backend=backend if backend == "torch" else None, runtime=runtime)
    cached = onnx_cache_path(checkpoint, runtime.cache_dir).is_file()
    assert planner.backend == backend and cached == (backend == "onnxruntime")
    assert isinstance(planner, Planner) and planner.name == "vectorized" and not planner.needs_raster
    road_map = straight_road()
    frames = [scene(), scene(ego_xy=(-20.0, -1.0), ego_yaw=0.0), scene(ego_xy=(40.0, 0.5), ego_yaw=-0.1)]
    batch = [planning_input(planner, f, road_map) for f in frames]
    assert all(item.raster is None for item in batch)
    plans = planner.plan(batch)
    with torch.no_grad():
        expected = model.eval()(*scene_inputs(frames, [road_map] * 3)).numpy()
    assert plans.shape == (3, 12, 3) and plans.dtype == np.float64
    np.testing.assert_allclose(plans, expected, atol=1e-5)  # against torch, in a batch of 3
    for row, item in enumerate(batch):  # batching changes nothing
        np.testing.assert_allclose(planner.plan([item]), plans[row : row + 1], atol=1e-5)
    alone = SceneFrame(
        ego_xy_m=np.zeros(2), ego_yaw_rad=0.0, ego_extent_m=np.array([4.5, 1.9]), ego_velocity_mps=np.zeros(2)
    )  # no agents, no map: only the ego's row is valid
    assert np.isfinite(planner.plan([PlanningInput(alone, EMPTY_MAP)])).all()


def test_the_server_plans_two_worlds_in_shared_batches_on_onnx_runtime(tmp_path: Path) -> None:
    """Two lockstep worlds over Zenoh on loopback: their observations share planner calls, and every action
    is the plan the network makes for that observation alone (batching changes no world's plan)."""
    import threading

    from bridge.client import WorldClient
    from bridge.convert import map_message_from_road_map, road_map_from_message, scene_from_observation
    from bridge.endpoints import free_endpoint
    from server.server import Server
    from server.settings import ServerSettings
    from unity_protocol.messages import EgoState, Observation, WorldHello

    torch.manual_seed(0)
    checkpoint = tmp_path / "vectorized.safetensors"
    save_checkpoint(checkpoint, create_network("vectorized", **SMALL), "vectorized", {})
    planner = NetworkPlanner(checkpoint, runtime=PlannerRuntime(cache_dir=tmp_path / "cache"))
    assert planner.backend == "onnxruntime"
    endpoint, road_map = free_endpoint(), straight_road()
    actions: dict[str, list[tuple[Observation, np.ndarray]]] = {}
    errors: list[BaseException] = []

    def drive(world_id: str, lane_y_m: float) -> None:
        try:
            hello = WorldHello(world_id=world_id)
            with WorldClient(hello, connect=[endpoint], query_timeout_s=10.0, reconnect_deadline_s=20.0) as world:
                world.send_map(map_message_from_road_map(road_map, world_id, 0))
                for step in range(20):
                    ego = EgoState(x_m=-50.0 + step, y_m=lane_y_m, yaw_rad=0.02 * lane_y_m, vx_mps=8.0, vy_mps=0.0)
                    obs = Observation(world_id=world_id, episode_id=0, step=step, sim_time_s=0.1 * step, ego=ego)
                    action = world.step(obs)
                    plan = np.array([[w.x_m, w.y_m, w.yaw_rad] for w in action.trajectory_ego])
                    actions.setdefault(world_id, []).append((obs, plan))
        except BaseException as exc:  # reported to the test thread below
            errors.append(exc)

    with Server(ServerSettings(listen=[endpoint], planner="network"), planner) as server:
        threads = [threading.Thread(target=drive, args=(f"vec-{i}", 0.6 * i - 0.3)) for i in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(120)
    assert not errors, errors
    assert sum(server.batch_sizes) == 40 and max(server.batch_sizes) == 2
    wire_map = road_map_from_message(map_message_from_road_map(road_map, "vec-0", 0))
    for steps in actions.values():
        for obs, plan in steps[::5]:
            alone = planner.plan([PlanningInput(scene_from_observation(obs), wire_map)])[0]
            np.testing.assert_allclose(plan, alone, atol=1e-4)
