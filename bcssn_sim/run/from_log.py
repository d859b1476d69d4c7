"""``eval --from-log LOG``: re-drive the episodes of a wire log closed loop, with the run's planner, from their
logged start.

An episode whose map names a scenario of the suite and a seed (the mock world's) is driven again by the mock
world: its episode is a pure function of scenario and seed (``world.scenarios``), so it starts where the logged
one started and its traffic is the same traffic, reacting to the new planner as it reacted to the old one. An
episode from anywhere else (Unity, the reference client, a foreign world) is exported as an l5kit dataset
directory (``model.data.dataset_dir.DatasetWriter``, the mock world's own writer) and driven by the log-replay
world (``world.replay``): the ego starts at its first logged pose and is moved by the new plans, the other agents
follow the log (non-reactive, as l5kit's ``use_agents_gt``). Both talk to the run's server over Zenoh as any
world does; the run's result is one ``EvalResult``, episode i being the log's i-th episode (by world, then
episode id).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from bcssn_sim.run.config import RunConfig
from bcssn_sim.run.processes import server_command, serving
from bridge.endpoints import free_endpoint
from model.evaluation.episodes import EpisodeMetrics
from model.evaluation.result import EvalResult, RunSettings
from model.evaluation.table import format_table
from server.settings import ready_line_planner
from server.wirelog import LoggedEpisode, WireLogError, read_episodes

if TYPE_CHECKING:
    from bridge.client import WorldClient

SCENARIO_PREFIX = "from-log"


def replayable(episode: LoggedEpisode) -> bool:
    return episode.map_message is not None and bool(episode.steps)


def drives_in_mock_world(episode: LoggedEpisode) -> bool:
    """Whether the episode came from the scenario suite: its map names one of the suite's scenarios and a seed."""
    from world.scenarios import SCENARIOS

    return episode.scenario in SCENARIOS and episode.seed is not None


def export_l5kit(episode: LoggedEpisode, directory: Path) -> Path:
    """The logged episode as an l5kit dataset directory (one scene: every answered observation's frame, its map)."""
    from bridge.convert import road_map_from_message, scene_from_observation
    from model.data.dataset_dir import DatasetWriter

    assert episode.map_message is not None
    frames = [scene_from_observation(step.observation) for step in episode.steps]
    with DatasetWriter(directory) as writer:
        writer.append_scene(frames, road_map_from_message(episode.map_message), host=f"log-{episode.world_id}")
    return directory


def run_from_log(config: RunConfig, default_name: str = SCENARIO_PREFIX) -> int:
    """Start the run's server, re-drive every replayable episode of ``config.from_log``, print the table and
    write the result (``config.json_path``). Exit code 2 for a log that cannot be used, 1 when an episode
    failed."""
    assert config.from_log is not None
    try:
        logged = [e for e in read_episodes(config.from_log) if replayable(e)]
    except (OSError, WireLogError) as exc:
        print(f"bcssn-sim eval --from-log: {exc}", file=sys.stderr)
        return 2
    if not logged:
        print(f"bcssn-sim eval --from-log: {config.from_log} holds no episode with a map and a step", file=sys.stderr)
        return 2
    endpoint = config.listen or free_endpoint()
    done: list[EpisodeMetrics] = []
    failed: list[int] = []
    with tempfile.TemporaryDirectory(prefix="bcssn-from-log-") as tmp:
        with serving(server_command(config, endpoint, Path(tmp))) as ready:
            planner = ready_line_planner(ready)
            for index, episode in enumerate(logged):
                try:
                    metrics = redrive(config, endpoint, episode, index, Path(tmp) / f"l5kit-{index}")
                except Exception as exc:  # one episode's failure is reported; the others still run
                    print(f"bcssn-sim: {episode.path}: {type(exc).__name__}: {exc}", file=sys.stderr)
                    failed.append(index)
                    continue
                done.append(metrics)
                how = "mock world" if drives_in_mock_world(episode) else "log replay (non-reactive agents)"
                print(
                    f"{episode.path}: {episode.world_id} episode {episode.episode_id} re-driven by {planner} in the "
                    f"{how}: {metrics.steps} steps (logged {len(episode.steps)}), collisions "
                    + ", ".join(f"{kind.value} {n}" for kind, n in metrics.collisions.items()),
                    flush=True,
                )
    run = RunSettings(
        scenario=f"{default_name}:{config.from_log}",
        seed=0,
        episodes_requested=len(logged),
        ego_model=config.ego_model,
        perception=config.perception,
    )
    result = EvalResult.build(
        planner,
        run,
        done,
        label=config.label,
        checkpoint=None if config.server.checkpoint is None else str(config.server.checkpoint),
        missing_episodes=failed,
    )
    print(format_table(result))
    if config.json_path is not None:
        result.write(config.json_path)
        print(f"metrics written to {config.json_path}")
    return 1 if failed else 0


def redrive(config: RunConfig, endpoint: str, episode: LoggedEpisode, index: int, scratch: Path) -> EpisodeMetrics:
    """One logged episode against the server at ``endpoint``, as run episode ``index``."""
    from bridge.client import WorldClient
    from unity_protocol.messages import WorldHello

    logged_hello = episode.hello or WorldHello(world_id="unset", world_name="unknown")
    hello = logged_hello.model_copy(
        update={"world_id": f"from-log-{os.getpid()}-{index}", "instance_id": None, "world_name": "from-log"}
    )
    with WorldClient(hello, connect=[endpoint], zenoh_config=config.zenoh_config) as client:
        if drives_in_mock_world(episode):
            return _mock_world(client, config, episode, index)
        return _log_replay(client, episode, index, scratch)


def _mock_world(client: WorldClient, config: RunConfig, episode: LoggedEpisode, index: int) -> EpisodeMetrics:
    from bcssn_sim.run.worlds import run_one_episode
    from world.camera import CameraConfig
    from world.ego import EGO_MODELS
    from world.sim import MockWorld

    vehicle = client.hello.vehicle
    camera = CameraConfig() if client.hello.perception == "camera" else None
    world = MockWorld(vehicle, EGO_MODELS[config.ego_model](vehicle), camera)
    assert episode.scenario is not None and episode.seed is not None  # drives_in_mock_world said so
    world.reset(episode.scenario, episode.seed, index)
    start, logged = world.observation(client.world_id).ego, episode.steps[0].observation.ego
    if (start.x_m, start.y_m, start.yaw_rad) != (logged.x_m, logged.y_m, logged.yaw_rad):
        raise ValueError(
            f"the mock world's {episode.scenario} seed {episode.seed} starts at ({start.x_m}, {start.y_m}, "
            f"{start.yaw_rad}), the logged episode at ({logged.x_m}, {logged.y_m}, {logged.yaw_rad}): another suite"
        )
    return run_one_episode(client, world, index, episode.scenario, episode.seed)


def _log_replay(client: WorldClient, episode: LoggedEpisode, index: int, scratch: Path) -> EpisodeMetrics:
    from model.data.dataset_dir import open_dataset
    from unity_protocol.messages import EpisodeEnd
    from world.loop import run_episode
    from world.replay import ReplayWorld

    world = ReplayWorld(open_dataset(export_l5kit(episode, scratch)))
    world.reset(0, index)
    client.send_map(world.map_message(client.world_id))
    metrics = run_episode(world, client.world_id, client.step)
    name = f"log:{episode.world_id}/ep{episode.episode_id}"
    client.end_episode(
        EpisodeEnd(
            world_id=client.world_id,
            episode_id=index,
            scenario=name[:256],
            seed=0,
            steps=metrics.steps,
            miles=metrics.miles,
            collisions=metrics.collisions,
        )
    )
    return metrics.model_copy(update={"scenario": name, "seed": 0, "episode_id": index})
