"""DAgger's data collection in the mock world (Ross et al. 2011): the learned planner drives, the expert
labels the states it visits, and the labels are written as l5kit zarr scenes.

Every ``label_every_steps`` steps of the learner's episode the world is branched (its state copied) and
the expert drives the branch for the 1.2 s of a target; the scene written is the state the learner
reached followed by the expert's 12 frames from it. So the training sample of that scene's first frame
is a state of the learner's distribution with the expert's driving as its target (its other frames are
the expert's own states, their targets the rest of its drive). The learner's episode itself goes on
undisturbed.
"""

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bridge.convert import road_map_from_message
from model.data.samples import FUTURE_NUM_FRAMES
from model.data.writer import ZarrEpisodeWriter
from model.planners.base import Planner
from model.planners.expert import ExpertPlanner
from model.scene import SceneFrame
from world.loop import LOCAL_WORLD_ID, plan_action, run_local_episode
from world.scenarios import suite_schedule
from world.sim import MockWorld

DAGGER_HOST = "dagger"  # the scenes' l5kit host, so that aggregated data shows where each scene came from


@dataclass(frozen=True)
class CollectionResult:
    episodes: int
    learner_steps: int
    labelled_frames: int  # scenes written: one learner-visited state each
    learner_miles: float
    learner_collisions: int


def branch(world: MockWorld) -> MockWorld:
    """A copy of ``world`` that can step on its own: its state is immutable except the path and collisions."""
    copied = copy.copy(world)
    copied.ego_path_xy_m = list(world.ego_path_xy_m)
    copied.collided = dict(world.collided)
    return copied


def expert_frames(world: MockWorld, expert: Planner, steps: int = FUTURE_NUM_FRAMES) -> list[SceneFrame]:
    """The scene now and the ``steps`` frames the expert drives from it, on a branch of ``world``."""
    road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))
    own = branch(world)
    frames = [own.scene()]
    for _ in range(steps):
        if own.done:
            break
        own.apply(plan_action(expert, own.observation(LOCAL_WORLD_ID), road_map, own.vehicle))
        frames.append(own.scene())
    return frames


class ExpertLabeller:
    """``world.loop.EpisodeHooks``: every ``every_steps`` steps of the learner, one expert-labelled scene."""

    def __init__(self, writer: ZarrEpisodeWriter, expert: Planner, every_steps: int) -> None:
        self.writer, self.expert, self.every_steps = writer, expert, every_steps
        self.labelled = 0

    def start(self, world: MockWorld) -> None:
        self._label(world)

    def after_step(self, world: MockWorld) -> None:
        if world.step % self.every_steps == 0 and not world.done:
            self._label(world)

    def finish(self, world: MockWorld) -> None:
        pass

    def _label(self, world: MockWorld) -> None:
        frames = expert_frames(world, self.expert)
        if len(frames) == FUTURE_NUM_FRAMES + 1:  # near the episode's end the expert has no full 1.2 s to drive
            self.writer.append_scene(frames, world.road_map, host=DAGGER_HOST)
            self.labelled += 1


def collect_round(
    learner: Planner, out: Path, episodes: int, seed: int, label_every_steps: int = 5, scenario: str = "all"
) -> CollectionResult:
    """The learner drives ``episodes`` suite episodes (seeds from ``seed``); the expert's labels go to the new
    zarr ``out`` (written under a temporary name, renamed when complete)."""
    partial = out.with_name(out.name + ".partial")
    world, expert = MockWorld(), ExpertPlanner()
    steps = miles = collisions = 0.0
    with ZarrEpisodeWriter(partial, overwrite=True) as writer:
        labeller = ExpertLabeller(writer, expert, label_every_steps)
        for episode_id, (name, episode_seed) in enumerate(suite_schedule(scenario, episodes, seed)):
            metrics = run_local_episode(world, learner, name, episode_seed, episode_id, hooks=labeller)
            steps, miles = steps + metrics.steps, miles + metrics.miles
            collisions += sum(metrics.collisions.values())
    partial.rename(out)
    return CollectionResult(episodes, int(steps), labeller.labelled, float(miles), int(collisions))


def mock_world_collector(
    episodes: int, seed: int, label_every_steps: int = 5, scenario: str = "all"
) -> Callable[[Path, Path, int], dict[str, Any]]:
    """model.training.dagger's collector (its ``Collector``; the world does not import the trainer): round r
    drives ``episodes`` episodes from seed + (r - 1) * episodes with the checkpoint's network (torch backend, on
    the rasters its checkpoint records)."""

    def collect(checkpoint: Path, out: Path, round_number: int) -> dict[str, Any]:
        from model.planners.learned import NetworkPlanner

        learner = NetworkPlanner(checkpoint, backend="torch")
        first_seed = seed + (round_number - 1) * episodes
        return asdict(collect_round(learner, out, episodes, first_seed, label_every_steps, scenario))

    return collect
