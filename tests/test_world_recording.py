"""Recording episodes with perturbations into l5kit zarr, read back with the project's reader."""

import numpy as np

from model.data.l5kit_zarr import L5kitZarr
from model.data.writer import ZarrEpisodeWriter
from model.planners.expert import ExpertPlanner
from model.polyline import project
from world.loop import run_local_episode
from world.recording import EpisodeRecorder, PerturbationConfig, perturbation_schedule
from world.sim import MockWorld


def test_perturbation_schedule_is_deterministic_and_bounded():
    config = PerturbationConfig()
    a = perturbation_schedule(np.random.default_rng(3), 200, config)
    assert np.array_equal(a, perturbation_schedule(np.random.default_rng(3), 200, config))
    pushing = np.abs(a[:, 0]) > 0
    assert 0 < pushing.sum() < 0.5 * len(a)  # occasional, not constant
    assert np.abs(a[:, 0]).max() <= config.lateral_m[1] / config.duration_steps[0] + 1e-12


def test_recorded_episodes_read_back_with_the_expert_recovering(tmp_path):
    path = tmp_path / "mock.zarr"
    world, planner = MockWorld(), ExpertPlanner()
    with ZarrEpisodeWriter(path) as writer:
        recorder = EpisodeRecorder(writer)
        scenes_per_episode = []
        for episode_id, (scenario, seed) in enumerate([("plain", 0), ("cut_in", 1)]):
            metrics = run_local_episode(world, planner, scenario, seed, episode_id, hooks=recorder)
            scenes_per_episode.append(writer.num_scenes - sum(scenes_per_episode))
    data = L5kitZarr(path)
    assert data.num_scenes == sum(scenes_per_episode) and min(scenes_per_episode) > 1  # split at the pushes
    assert data.road_map(0).route == ("E2_in", "E2_x", "E2_out")
    assert np.allclose(data.scene_ego_extent_m, world.ego_extent_m)  # the world's ego, not l5kit's car
    # The ego leaves the lane centre when pushed and the expert brings it back.
    last_episode = np.concatenate([data.scene_frame_range(i) for i in range(scenes_per_episode[0], data.num_scenes)])
    _, lateral = project(world.scenario.ego_path, data.ego_xy_m[last_episode])
    assert np.abs(lateral).max() > 0.3
    assert np.median(np.abs(lateral)) < 0.3
    assert metrics.steps == 150


def test_no_scene_of_a_recording_crosses_a_push(tmp_path):
    """Targets end at a scene's end, so a push may only ever be the step into a scene's first frame."""
    world, planner = MockWorld(), ExpertPlanner()
    with ZarrEpisodeWriter(tmp_path / "mock.zarr") as writer:
        recorder = EpisodeRecorder(writer)
        run_local_episode(world, planner, "lead_brake", 4, hooks=recorder)
    data = L5kitZarr(tmp_path / "mock.zarr")
    push_steps = set((np.nonzero(np.any(recorder.schedule != 0, axis=1))[0] + 1).tolist())  # frame k follows step k-1
    recorded_steps = []
    for scene in range(data.num_scenes):
        steps = np.rint(data.frames["timestamp"][list(data.scene_frame_range(scene))] / 1e8).astype(int)
        assert len(steps) > 1 and np.all(np.diff(steps) == 1)
        assert not push_steps & set(steps[1:].tolist())
        recorded_steps.extend(steps.tolist())
    mid_push = {k for k in push_steps if k + 1 in push_steps}  # followed by another push: a frame with no target
    assert set(recorded_steps) == set(range(151)) - mid_push
