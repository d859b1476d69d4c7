"""`eval --from-log`: logged sessions re-driven closed loop with another planner, over Zenoh, into an EvalResult.

A session of the Python reference client that behaves as Unity (constant velocity into a slower lead car) is
re-driven by the log-replay world (its map names no scenario): with the planner that drove, it runs into the lead
car again; with the expert, it does not. A mock-world session is re-driven by the mock world from the same
scenario and seed."""

from pathlib import Path

import pytest
from test_wirelog import logging_server, mock_world_session

from bcssn_sim.cli import main
from bcssn_sim.run.from_log import drives_in_mock_world, export_l5kit
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.unity_client import ReferenceScene, UnityReferenceClient
from model.data.dataset_dir import open_dataset
from model.evaluation.result import EvalResult
from server.wirelog import read_episodes
from unity_protocol.messages import EpisodeEnd, WorldHello

STEPS = 100  # 10 s at 10 m/s behind a car 30 m ahead at 6 m/s: constant velocity hits it after about 6.5 s


@pytest.fixture(scope="module")
def unity_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("unity-wire")
    endpoint = free_endpoint()
    with logging_server(endpoint, "constant-velocity", directory):
        client = WorldClient(WorldHello(world_id="unity-0", world_name="unity-reference"), connect=[endpoint])
        scene = ReferenceScene(0)
        world = UnityReferenceClient(client, scene.start_ego())
        with client:
            world.drive(scene, steps=STEPS)
            end = EpisodeEnd(world_id="unity-0", episode_id=0, scenario="", seed=0, steps=STEPS, miles=0.6)
            client.end_episode(end)
    return directory


def test_a_unity_log_is_an_l5kit_dataset_for_the_log_replay_world(unity_log: Path, tmp_path: Path) -> None:
    (episode,) = read_episodes(unity_log)
    assert not drives_in_mock_world(episode)
    dataset = open_dataset(export_l5kit(episode, tmp_path / "l5kit"))
    assert dataset.num_scenes == 1 and len(dataset.scene_frame_range(0)) == STEPS
    first = dataset.scene_frame(dataset.scene_frame_range(0)[0])
    assert tuple(first.ego_xy_m) == pytest.approx((episode.steps[0].observation.ego.x_m, 0.0), abs=1e-4)
    assert len(first.agents_xy_m) == 1  # the lead car


def from_log(log: Path, planner: str, out: Path) -> EvalResult:
    assert main(["eval", "--from-log", str(log), "--planner", planner, "--no-record", "--json", str(out)]) == 0
    return EvalResult.read(out)


@pytest.mark.slow
def test_a_unity_session_is_re_driven_closed_loop_by_another_planner(unity_log: Path, tmp_path: Path) -> None:
    same = from_log(unity_log, "constant-velocity", tmp_path / "cv.json")
    other = from_log(unity_log, "expert", tmp_path / "expert.json")
    assert same.planner == "constant-velocity" and other.planner == "expert"
    assert len(same.episodes) == len(other.episodes) == 1
    assert same.episodes[0].steps == other.episodes[0].steps == STEPS - 1  # every logged frame after the first
    assert same.collisions_per_1000_miles.front.count == 1, "the logged situation: into the lead car"
    assert other.collisions_per_1000_miles.total.count == 0, "the expert keeps its distance"
    assert other.miles < same.miles  # it slowed down behind the lead car
    assert same.episodes[0].scenario == "log:unity-0/ep0"


@pytest.mark.slow
def test_a_mock_world_session_is_re_driven_in_the_mock_world(tmp_path: Path) -> None:
    mock_world_session(tmp_path / "wire", "expert", episodes=2)
    result = from_log(tmp_path / "wire", "constant-velocity", tmp_path / "cv.json")
    logged = read_episodes(tmp_path / "wire")
    assert [(e.scenario, e.steps) for e in result.episodes] == [(e.scenario, len(e.steps)) for e in logged]
    assert result.collisions_per_1000_miles.front.count >= 1  # constant velocity runs into the suite's lead cars
