"""Log replay of l5kit scenes (world/replay.py): l5kit's kinematic ego update, its closed-loop metrics,
the world over Zenoh like any other, and the ego leaving the map."""

import json

import numpy as np
import pytest
from local_server import serve, world_against

from bcssn_sim.cli import main
from bridge.client import WorldClient
from bridge.convert import waypoints
from bridge.endpoints import free_endpoint
from model.data.dataset_dir import DatasetWriter, open_dataset
from model.data.l5kit_zarr import L5kitZarr
from model.evaluation.l5kit_closed_loop import summarize
from model.planners.expert import ExpertPlanner
from model.planners.registry import make_planner
from unity_protocol.messages import Action, Controls, WorldHello
from world.loop import plan_action, run_episode, run_local_episode
from world.recording import EpisodeRecorder
from world.replay import ReplayError, ReplayWorld, parse_scenes, replay_scenes
from world.sim import MockWorld


def action_to(world: ReplayWorld, xy_m: np.ndarray, yaw_rad: float) -> Action:
    """An action whose first world waypoint is the given pose (the rest repeat it)."""
    plan = np.tile([xy_m[0], xy_m[1], yaw_rad], (12, 1))
    return Action(
        world_id="t",
        episode_id=world.episode_id,
        step=world.step,
        trajectory_ego=waypoints(np.zeros((12, 3))),
        trajectory_world=waypoints(plan),
        controls=Controls(drive_force_n=0, brake_force_n=0, steering_rad=0),
        planner_latency_ms=0.0,
    )


def follow_the_log(world: ReplayWorld, lateral_m: float = 0.0) -> None:
    """Step the episode with the logged ego's next pose, moved ``lateral_m`` to its left."""
    data = world.dataset
    while not world.done:
        frame = world.frames[world.step + 1]
        yaw = float(data.ego_yaw_rad[frame])
        world.apply(action_to(world, data.ego_xy_m[frame] + lateral_m * np.array([-np.sin(yaw), np.cos(yaw)]), yaw))


@pytest.fixture(scope="module")
def sample(l5kit_sample_path) -> L5kitZarr:
    return L5kitZarr(l5kit_sample_path)


def test_following_the_log_reproduces_it(sample):
    world = ReplayWorld(sample)
    world.reset(0, 0)
    follow_the_log(world)
    metrics = world.scene_metrics()
    assert metrics.steps == sample.num_frames - 1 == 247
    assert max(metrics.displacement_error_l2_m) == pytest.approx(0.0, abs=1e-9)
    assert len(metrics.distance_to_reference_m) == int(248 * 0.8)
    assert max(metrics.distance_to_reference_m) == pytest.approx(0.0, abs=1e-9)
    assert metrics.simulated_miles == pytest.approx(world.episode_metrics.miles)
    assert not metrics.failed["displacement_error_l2"] and not metrics.failed["distance_ref_trajectory"]


def test_the_agents_are_the_logged_ones_around_the_simulated_ego(sample):
    world = ReplayWorld(sample)
    world.reset(0, 0)
    for _ in range(30):
        world.apply(action_to(world, world.ego_xy_m, world.ego_yaw_rad))  # the ego stands still
    scene = world.scene()
    logged = sample.scene_frame(30)
    assert np.array_equal(scene.agents_xy_m, logged.agents_xy_m) and np.array_equal(scene.ego_xy_m, sample.ego_xy_m[0])
    assert np.allclose(
        world.scene_metrics().displacement_error_l2_m, np.linalg.norm(sample.ego_xy_m[:31] - sample.ego_xy_m[0], axis=1)
    )


def test_an_offset_ego_has_that_displacement_and_distance_to_the_log(sample):
    world = ReplayWorld(sample)
    world.reset(0, 0)
    follow_the_log(world, lateral_m=5.0)
    metrics = world.scene_metrics()
    assert np.allclose(metrics.displacement_error_l2_m[1:], 5.0)
    assert metrics.failed["distance_ref_trajectory"], "5 m from the logged path is past l5kit's 4 m"
    assert not metrics.failed["displacement_error_l2"]


@pytest.mark.timeout(120)
def test_replay_over_zenoh_matches_the_in_process_loop(sample):
    planner = "constant-velocity"
    endpoint = free_endpoint()
    with serve(endpoint, planner):
        with WorldClient(WorldHello(world_id="replay-test", world_name="l5kit-replay"), connect=[endpoint]) as client:
            (remote,) = replay_scenes(client, ReplayWorld(sample), range(1), progress=False)
    local_world = ReplayWorld(sample)
    local_world.reset(0, 0)
    local_planner = make_planner(planner)
    run_episode(local_world, "local", lambda obs: plan_action(local_planner, obs, local_world.road_map))
    local = local_world.scene_metrics()
    assert remote.steps == local.steps == 247
    assert np.allclose(remote.displacement_error_l2_m, local.displacement_error_l2_m)
    assert remote.collision_frames == local.collision_frames and remote.failed == local.failed
    summary = summarize(planner, [remote])
    assert summary.validators["displacement_error_l2"].failed_scenes == int(remote.failed["displacement_error_l2"])


def test_an_ego_that_leaves_the_map_ends_its_episode(tmp_path):
    with DatasetWriter(tmp_path / "mock") as writer:
        run_local_episode(MockWorld(), ExpertPlanner(), "plain", 0, hooks=EpisodeRecorder(writer))
    world = ReplayWorld(open_dataset(tmp_path / "mock"), max_off_map_m=10.0)
    world.reset(0, 0)
    sideways = np.array([-np.sin(world.ego_yaw_rad), np.cos(world.ego_yaw_rad)])
    steps = 0
    while not world.done:
        world.apply(action_to(world, world.ego_xy_m + 3.0 * sideways, world.ego_yaw_rad))  # 3 m left per step
        steps += 1
    assert world.left_map_at_step == steps < len(world.frames) - 1
    assert world.scene_metrics().left_map_at_step == steps


def test_bad_scene_choices_are_refused(sample):
    assert parse_scenes(":", 5) == range(5) and parse_scenes("1:3", 5) == range(1, 3)
    assert parse_scenes("2", 5) == range(2, 3)
    for text in ("3:9", "x", "4:2"):
        with pytest.raises(ReplayError):
            parse_scenes(text, 5)
    with pytest.raises(ReplayError, match="not in"):
        ReplayWorld(sample).reset(1, 0)


@pytest.mark.timeout(120)
def test_world_replay_cli_writes_the_summary_and_refuses_bad_data(l5kit_sample_path, tmp_path, capsys):
    flags = ["--replay", str(l5kit_sample_path), "--no-progress", "--json", str(tmp_path / "replay.json")]
    assert world_against("constant-velocity", *flags) == 0
    summary = json.loads((tmp_path / "replay.json").read_text())
    assert summary["scenes"] == 1 and summary["steps"] == 247 and summary["planner"] == "constant-velocity"
    assert set(summary["validators"]) == {
        "displacement_error_l2",
        "distance_ref_trajectory",
        "collision_front",
        "collision_side",
        "collision_rear",
    }
    assert "displacement error L2" in capsys.readouterr().out
    assert main(["world", "--replay", str(tmp_path), "--no-progress"]) == 2
    assert "exactly one zarr" in capsys.readouterr().err
    assert main(["world", "--replay", str(l5kit_sample_path), "--scenes", "3:5"]) == 2
    assert "scenes 0..0" in capsys.readouterr().err


@pytest.mark.timeout(180)
def test_eval_replay_runs_l5kits_protocol_on_the_sample(l5kit_sample_path, tmp_path):
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "bcssn_sim.cli",
            "eval",
            "--planner",
            "constant-velocity",
            "--replay",
            str(l5kit_sample_path),
            "--no-record",
            "--json",
            str(tmp_path / "replay.json"),
        ],
        capture_output=True,
        text=True,
        timeout=170,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((tmp_path / "replay.json").read_text())
    assert summary["scenes"] == 1 and summary["planner"] == "constant-velocity"
