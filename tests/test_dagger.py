"""DAgger: one round of collection writes, for states the learner visited, the expert's driving as targets."""

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from bridge.convert import road_map_from_message
from model.data.dataset import EgoPlanningDataset
from model.data.dataset_dir import open_dataset
from model.planners.base import planning_input
from model.planners.constant_velocity import ConstantVelocityPlanner
from model.planners.expert import ExpertPlanner
from model.scene import SceneFrame, world_to_ego
from world.dagger import DAGGER_HOST, collect_round
from world.loop import LOCAL_WORLD_ID, run_local_episode
from world.sim import MockWorld

SCENARIO, SEED, EVERY = "lead_brake", 7, 10


class Visits:
    """Hooks that keep the scene of every state the learner's episode passed through."""

    def __init__(self) -> None:
        self.scenes: list[SceneFrame] = []

    def start(self, world: MockWorld) -> None:
        self.scenes.append(world.scene())

    def after_step(self, world: MockWorld) -> None:
        self.scenes.append(world.scene())

    def finish(self, world: MockWorld) -> None:
        pass


def test_one_round_adds_expert_labelled_frames_of_the_states_the_learner_visited(tmp_path: Path):
    learner = ConstantVelocityPlanner()  # keeps its speed into the braking lead, where the expert brakes
    world, visits = MockWorld(), Visits()
    run_local_episode(world, learner, SCENARIO, SEED, 0, hooks=visits)  # the learner's episode, on its own
    road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))

    out = tmp_path / "round_1.zarr"
    result = collect_round(learner, out, episodes=1, seed=SEED, label_every_steps=EVERY, scenario=SCENARIO)
    assert out.is_dir() and not (tmp_path / "round_1.zarr.partial").exists()
    data = open_dataset(out)
    steps = len(visits.scenes) - 1
    labelled_steps = [step for step in range(0, steps, EVERY) if step + 12 <= steps]  # a full 1.2 s to label
    assert data.num_scenes == result.labelled_frames == len(labelled_steps)
    assert set(np.asarray(data.scenes["host"]).tolist()) == {DAGGER_HOST}

    samples = EgoPlanningDataset(out)
    expert, departs = ExpertPlanner(), {}
    for scene_index, step in enumerate(labelled_steps):
        first = data.scene_frame_range(scene_index)[0]
        visited = visits.scenes[step]
        np.testing.assert_allclose(data.ego_xy_m[first], visited.ego_xy_m, atol=1e-3)  # where the learner was
        target = samples[first]["target_positions"].numpy()
        available = samples[first]["target_availabilities"].numpy() > 0
        assert available.all()
        expert_plan = expert.plan([planning_input(expert, visited, road_map)])[0, :, :2]
        learner_went = world_to_ego(
            np.array([s.ego_xy_m for s in visits.scenes[step + 1 : step + 13]]), visited.ego_xy_m, visited.ego_yaw_rad
        )
        to_expert = np.abs(target - expert_plan).max()
        assert to_expert < 0.5, (step, to_expert)  # the expert's drive from there (its own re-plans, 1.2 s)
        departs[step] = np.abs(target - learner_went).max() if len(learner_went) == 12 else 0.0
    assert max(departs.values()) > 2.0, departs  # somewhere the expert's target is not where the learner went
    assert result.learner_steps == steps


@pytest.mark.slow
def test_dagger_rounds_aggregate_the_labels_and_resume_where_they_stopped(tmp_path: Path):
    import torch

    from model.networks import create_network  # noqa: F401  (registers the networks)
    from model.networks.checkpoint import read_checkpoint_info
    from model.training.config import TrainConfig
    from model.training.dagger import run_dagger
    from tests.test_networks import SMALL

    expert = ExpertPlanner()
    train_zarr, val_zarr = tmp_path / "train.zarr", tmp_path / "val.zarr"
    collect_round(expert, train_zarr, episodes=1, seed=11, label_every_steps=20, scenario=SCENARIO)
    collect_round(expert, val_zarr, episodes=1, seed=12, label_every_steps=60, scenario=SCENARIO)
    torch.manual_seed(0)
    config = TrainConfig(
        network="bcssn",
        network_overrides=SMALL["bcssn"],
        out_dir=tmp_path / "run",
        epochs=1,
        batch_size=8,
        max_samples=16,
        progress=False,
        device="cpu",
    )
    calls: list[tuple[int, Path]] = []

    def collect(checkpoint: Path, out: Path, round_number: int) -> dict:
        # Constant velocity stands in for the checkpoint's network here (fast); the run hands over the checkpoint.
        calls.append((round_number, checkpoint))
        return asdict(collect_round(ConstantVelocityPlanner(), out, 1, 20 + round_number, 50, SCENARIO))

    state = run_dagger(config, [train_zarr], val_zarr, rounds=1, collect=collect)
    first, second = state.rounds
    assert calls == [(1, first.checkpoint)] and [r.round for r in state.rounds] == [0, 1]
    assert second.data == tmp_path / "run" / "dagger_1.zarr" and open_dataset(second.data).num_scenes > 0
    assert second.collection["labelled_frames"] == open_dataset(second.data).num_scenes
    training = read_checkpoint_info(second.checkpoint).metadata["training"]
    assert Path(training["init_checkpoint"]) == first.checkpoint  # round 1 continues from round 0's weights
    first_mtime = first.checkpoint.stat().st_mtime_ns

    again = run_dagger(config, [train_zarr], val_zarr, rounds=2, collect=collect)  # resume: only round 2 is new
    assert calls == [(1, first.checkpoint), (2, second.checkpoint)] and [r.round for r in again.rounds] == [0, 1, 2]
    assert first.checkpoint.stat().st_mtime_ns == first_mtime
    assert again.rounds[2].checkpoint is not None
