"""The wire log (server.wirelog) and open-loop re-planning (server.replan, `bcssn-sim replan`): a session of the
mock world logged by a real server over Zenoh on loopback, re-planned by the planner that drove it (every action
again, to the byte) and by another (per-step differences); a log cut at random bytes reads up to its last complete
record; a session through the Python reference client that behaves as Unity is logged as well."""

import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bcssn_sim.cli import main
from bcssn_sim.run.processes import cli_command
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.unity_client import ReferenceScene, UnityReferenceClient
from model.planners.registry import make_planner
from model.planners.runtime import PlannerRuntime
from server.server import Server
from server.settings import ServerSettings
from server.wirelog import (
    MAGIC,
    RecordKind,
    WireLogError,
    WireLogWriter,
    iter_records,
    read_episode,
    read_episodes,
    read_log,
    wire_log_session,
)
from unity_protocol import synthetic
from unity_protocol.codec import encode
from unity_protocol.messages import EpisodeEnd, MapMessage, WorldHello

ONE_THREAD = PlannerRuntime(threads=1)


def logging_server(endpoint: str, planner_name: str, directory: Path) -> Server:
    settings = ServerSettings(listen=[endpoint], planner=planner_name, recording=False, record_wire=directory)
    planner = make_planner(planner_name, runtime=ONE_THREAD)
    return Server(settings, planner, wire_log=WireLogWriter(directory, wire_log_session(planner, settings, ONE_THREAD)))


def mock_world_session(directory: Path, planner: str, episodes: int = 2) -> None:
    endpoint = free_endpoint()
    with logging_server(endpoint, planner, directory):
        assert main(["world", "--connect", endpoint, "--episodes", str(episodes), "--no-progress"]) == 0


@pytest.fixture(scope="module")
def expert_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("wire")
    mock_world_session(directory, "expert")
    return directory


def test_a_mock_world_session_is_logged_per_world_and_episode(expert_log: Path) -> None:
    episodes = read_episodes(expert_log)
    assert [(e.episode_id, e.scenario, e.seed) for e in episodes] == [(0, "plain", 0), (1, "lead_brake", 1)]
    for episode in episodes:
        assert episode.hello is not None and episode.map_message is not None and episode.map_message.lanes
        assert episode.end is not None and len(episode.steps) == episode.end.steps
        assert episode.torn_bytes == 0 and episode.observations_unanswered == 0
        assert episode.header["planner"]["name"] == "expert"
        assert episode.header["software"]["protocol"] and episode.header["software"]["bcssn_sim"]
        assert all(s.received_s <= s.sent_s for s in episode.steps)
    # the second episode's map went as a same_map_as reference: its file carries the full map it names
    second = read_log(episodes[1].path)
    assert [r.kind for r in second.records[:3]] == [RecordKind.HELLO, RecordKind.MAP_SOURCE, RecordKind.MAP]
    assert second.records[2].message().same_map_as is not None


def test_replanning_with_the_planner_that_drove_reproduces_every_action(expert_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "same.json"
    assert main(["replan", str(expert_log), "--planner", "expert", "--json", str(out), "--expect-identical"]) == 0
    result = json.loads(out.read_text())
    steps = [s for e in result["episodes"] for s in e["steps"]]
    assert len(steps) == sum(len(e.steps) for e in read_episodes(expert_log)) > 300
    assert all(s["action_identical"] and s["ade_m"] == 0.0 for s in steps)
    assert result["version_differences"] == []


def test_replanning_with_another_planner_reports_per_step_differences(expert_log: Path, tmp_path: Path) -> None:
    out, rrd = tmp_path / "other.json", tmp_path / "other.rrd"
    code = main(["replan", str(expert_log), "--planner", "constant-velocity", "--json", str(out), "--rrd", str(rrd)])
    assert code == 0
    result = json.loads(out.read_text())
    steps = [s for e in result["episodes"] for s in e["steps"]]
    assert not any(s["action_identical"] for s in steps)
    assert max(s["ade_m"] for s in steps) > 0.1
    assert {s["safety"]["action"] for s in steps} <= {"passed", "replaced"}
    for s in steps:
        assert len(s["new_plan"]) == len(s["logged_plan"]) == 12
        new, old = np.array(s["new_plan"]), np.array(s["logged_plan"])
        assert s["ade_m"] == pytest.approx(np.linalg.norm(new[:, :2] - old[:, :2], axis=1).mean())
    # the same step failing --expect-identical is the reproducibility check's exit code
    assert main(["replan", str(expert_log), "--planner", "constant-velocity", "--expect-identical"]) == 1
    entities = recorded_entities(rrd)
    assert any(e.endswith("/ep0/plan") for e in entities) and any(e.endswith("/ep0/replan") for e in entities)


def recorded_entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(path).stream().to_chunks()}


def test_a_version_mismatch_is_reported(expert_log: Path, tmp_path: Path) -> None:
    from server.replan import replan

    episode = read_episodes(expert_log)[0]
    episode.header["software"] = {**episode.header["software"], "bcssn_sim": "0.0.1"}
    result = replan([episode], make_planner("expert"), "expert")
    assert any(line.startswith("bcssn_sim: logged 0.0.1") for line in result.version_differences)
    assert "version mismatch: bcssn_sim: logged 0.0.1" in result.summary()


def synthetic_log(directory: Path, steps: int = 40) -> Path:
    """A log written by the writer itself: a hello, a map, ``steps`` observations and actions, an end."""
    with WireLogWriter(directory, {"software": {}, "planner": {"name": "synthetic"}}) as writer:
        hello = WorldHello(world_id="w0", world_name="synthetic")
        writer.record("w0", hello, encode(hello), 1.0)
        road = MapMessage(world_id="w0", episode_id=0, scenario="synthetic", seed=3)
        writer.record("w0", road, encode(road), 1.5)
        for step in range(steps):
            obs = synthetic.observation("w0", 0, step)
            act = synthetic.action(obs, drive_force_n=100.0 + step, planner_latency_ms=1.0)
            writer.record("w0", obs, encode(obs), 2.0 + step)
            writer.record("w0", act, encode(act), 2.5 + step)
        end = EpisodeEnd(world_id="w0", episode_id=0, scenario="synthetic", seed=3, steps=steps, miles=0.01)
        writer.record("w0", end, encode(end), 100.0)
    (path,) = directory.rglob("*.bcwl")
    return path


def test_a_log_cut_at_any_byte_reads_up_to_its_last_complete_record(tmp_path: Path) -> None:
    path = synthetic_log(tmp_path / "log")
    data = path.read_bytes()
    full = read_log(path)
    assert len(full.records) == 2 + 2 * 40 + 1 and full.torn_bytes == 0
    ends = [end for _, end in iter_records(data)]  # the offset after each complete record, the header first
    header_end = ends[0]
    rng = random.Random(34)
    cuts = sorted({rng.randrange(len(data)) for _ in range(300)} | {0, len(MAGIC), header_end, len(data) - 1})
    cut_file = tmp_path / "cut.bcwl"
    for cut in cuts:
        cut_file.write_bytes(data[:cut])
        if cut < header_end:
            with pytest.raises(WireLogError):
                read_log(cut_file)
            continue
        log = read_log(cut_file)
        kept = log.records
        complete = [end for end in ends if end <= cut]
        assert len(kept) == len(complete) - 1, f"cut at {cut}"
        assert kept == full.records[: len(kept)], f"cut at {cut}: a record read back differs"
        assert log.torn_bytes == cut - complete[-1]
        episode = read_episode(cut_file)
        answered = sum(r.kind == RecordKind.ACTION for r in kept)
        assert [s.observation.step for s in episode.steps] == list(range(answered))
        if len(kept) >= 2:  # the hello and the map
            assert episode.map_message is not None and episode.map_message.seed == 3


def test_a_corrupt_byte_ends_the_log_at_the_record_before_it(tmp_path: Path) -> None:
    path = synthetic_log(tmp_path / "log")
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle] ^= 0xFF
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert 0 < len(log.records) < 2 + 2 * 40 + 1 and log.torn_bytes > 0


def test_a_unity_reference_client_session_is_logged(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    directory = tmp_path / "wire"
    with logging_server(endpoint, "constant-velocity", directory):
        client = WorldClient(WorldHello(world_id="unity-0", world_name="unity-reference"), connect=[endpoint])
        world = UnityReferenceClient(client, ReferenceScene(0).start_ego())
        with client:
            world.drive(ReferenceScene(0), steps=30)
            client.end_episode(EpisodeEnd(world_id="unity-0", episode_id=0, scenario="", seed=0, steps=30, miles=0.2))
    (episode,) = read_episodes(directory)
    assert episode.scenario is None and episode.seed is None  # Unity's map names neither: log replay re-drives it
    assert len(episode.steps) == 30 and episode.hello is not None and episode.hello.world_name == "unity-reference"


def test_replan_help_imports_nothing_heavy() -> None:
    code = "import sys; from bcssn_sim.cli import build_parser; build_parser(); print(sorted(m for m in "
    code += "('zenoh', 'torch', 'rerun', 'onnxruntime') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.slow
def test_an_eval_with_record_wire_replans_bit_for_bit_with_bcssn_on_one_thread(tmp_path: Path) -> None:
    """The shipped BCSSN on ONNX Runtime, one planner thread, through `eval --record-wire` (server and world as
    child processes): `replan --planner bcssn` reproduces every action to the byte."""
    directory = tmp_path / "wire"
    command = cli_command(
        "eval", "--planner", "bcssn", "--episodes", "1", "--worlds", "1", "--world-processes", "1",
        "--planner-threads", "1", "--no-record", "--record-wire", str(directory), "--scenario", "lead_brake",
    )  # fmt: skip
    subprocess.run(command, check=True, capture_output=True, text=True, timeout=600)
    out = tmp_path / "bcssn.json"
    assert main(["replan", str(directory), "--planner", "bcssn", "--json", str(out), "--expect-identical"]) == 0
    result = json.loads(out.read_text())
    assert sum(len(e["steps"]) for e in result["episodes"]) >= 100
    assert result["version_differences"] == []


def test_wirelog_lists_the_episodes_and_exports_them_as_l5kit_datasets(
    expert_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from model.data.dataset_dir import open_dataset

    assert main(["wirelog", str(expert_log), "--json", "--l5kit", str(tmp_path / "l5kit")]) == 0
    rows = json.loads(capsys.readouterr().out)
    episodes = read_episodes(expert_log)
    assert [(r["world_id"], r["episode_id"], r["steps"]) for r in rows] == [
        (e.world_id, e.episode_id, len(e.steps)) for e in episodes
    ]
    for row, episode in zip(rows, episodes, strict=True):
        data = open_dataset(row["l5kit"])
        assert len(data.frames) == len(episode.steps)  # one frame per answered observation


def test_wirelog_of_no_log_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["wirelog", str(tmp_path)]) == 2
    assert "no wire log at" in capsys.readouterr().err
