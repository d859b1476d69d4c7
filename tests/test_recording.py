"""Session recording: a synthetic session is recorded to a real .rrd, then read back from the file.

The session: world "w0" drives episode 0 (30 steps, camera on the first 3, a raster every step,
a front and a side collision) and episode 1 (20 steps, no raster, no camera, a rear collision);
world "b:1" (a name that needs escaping in entity paths) drives episode 0 (10 steps, no collision).
"""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from bcssn_sim.cli.replay import configure
from bridge.endpoints import free_port
from model.raster_rgb import RASTER_AGENT_RGB, RASTER_EGO_RGB, raster_composite
from server.recording import SessionRecorder, rerun_binary, summarize_recording
from server.recording.viewer import listening
from unity_protocol import synthetic
from unity_protocol.errors import ErrorCode
from unity_protocol.messages import (
    Action,
    AgentBox,
    AgentLabel,
    CameraFrame,
    CollisionType,
    Observation,
    PixelDetection,
    SafetyVerdict,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
PLANNER = "constant_velocity"
FORCES = {"drive": 900.0, "brake": 0.0, "drag": 45.0, "rolling": 176.0, "grade": 0.0}


# three cars ahead in the next lane, the third a truck
AGENTS = [
    AgentBox(
        track_id=i,
        x_m=10.0 * i,
        y_m=3.5,
        yaw_rad=0.1 * i,
        length_m=4.5,
        width_m=1.9,
        label=AgentLabel.TRUCK if i == 3 else AgentLabel.CAR,
    )
    for i in range(1, 4)
]


def _camera(step: int) -> CameraFrame:
    image = np.random.default_rng(step).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    return synthetic.forward_camera(
        step, image, focal_px=400, detections=[PixelDetection(u_px=170, v_px=150, track_id=2)]
    )


def observation(
    world_id: str, episode_id: int, step: int, collisions: tuple[CollisionType, ...] = (), camera: bool = False
) -> Observation:
    """The ego drives +x at 10 m/s past ``AGENTS``."""
    return synthetic.observation(world_id, episode_id, step, AGENTS, collisions, _camera(step) if camera else None)


def action(obs: Observation) -> Action:
    return synthetic.action(obs, drive_force_n=900.0, planner_latency_ms=4.0 + obs.step % 3, steering_rad=0.01)


def synthetic_raster() -> np.ndarray:
    """Black background, a grey lane, an agent box and the ego box."""
    raster = np.zeros((224, 224, 5), np.float32)
    raster[:, 100:124, 2:5] = 0.5
    raster[60:78, 104:112, 0] = 1.0
    raster[110:120, 108:116, 1] = 1.0
    return raster


# (world, episode, steps, {step: collision types}, steps with a camera, with a raster)
EPISODES = [
    ("w0", 0, 30, {5: (CollisionType.FRONT,), 12: (CollisionType.SIDE,)}, range(3), True),
    ("w0", 1, 20, {7: (CollisionType.REAR,)}, range(0), False),
    ("b:1", 0, 10, {}, range(0), True),
]


def record_episode(
    recorder: SessionRecorder,
    world_id: str,
    episode_id: int,
    steps: int,
    collisions: dict[int, tuple[CollisionType, ...]],
    camera_steps: range,
    with_raster: bool,
    end: bool = True,
) -> None:
    recorder.log_episode_start(
        world_id, episode_id, scenario=f"scenario-{episode_id}", seed=100 + episode_id, planner=PLANNER
    )
    raster = synthetic_raster() if with_raster else None
    for step in range(steps):
        obs = observation(world_id, episode_id, step, collisions.get(step, ()), step in camera_steps)
        recorder.log_step(obs, action(obs), raster, FORCES)
    if end:
        counts: dict[CollisionType, int] = {}
        for kinds in collisions.values():
            for kind in kinds:
                counts[kind] = counts.get(kind, 0) + 1
        recorder.log_episode_end(
            world_id,
            synthetic.episode_end(world_id, episode_id, steps, f"scenario-{episode_id}", 100 + episode_id, counts),
            PLANNER,
        )


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("recording") / "session.rrd"
    with SessionRecorder(path=path, name="test-session") as recorder:
        for world_id, episode_id, steps, collisions, camera_steps, with_raster in EPISODES:
            record_episode(recorder, world_id, episode_id, steps, collisions, camera_steps, with_raster)
        recorder.log_error("w0", ErrorCode.INVALID, "observation refused: step went backwards")
    return path


def rerun_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([rerun_binary(), *args], capture_output=True, text=True, timeout=60)


def test_rerun_rrd_verify_passes_and_the_default_blueprint_is_in_the_file(session: Path) -> None:
    from rerun.chunk import RrdReader

    result = rerun_cli("rrd", "verify", str(session))
    assert result.returncode == 0, result.stdout + result.stderr
    reader = RrdReader(session)
    assert [entry.application_id for entry in reader.blueprints()] == ["bcssn-sim"]
    assert len(reader.recordings()) == 1


def _entity_columns(path: Path) -> dict[str, set[str]]:
    """Entity path -> component columns, from the file's manifest (RrdReader.store().summary())."""
    from rerun.chunk import RrdReader

    columns: dict[str, set[str]] = {}
    for line in RrdReader(path).store().summary().splitlines():
        entity = line.split()[0]
        cols = line.split("cols=[", 1)[1].rstrip("]")
        columns.setdefault(entity, set()).update(c.strip(" '") for c in cols.split(",") if c.strip())
    return columns


def test_entity_paths_and_components(session: Path) -> None:
    columns = _entity_columns(session)
    expected = {
        "/scene/w0/ep0/ego": "Boxes3D:centers",
        "/scene/w0/ep0/agents": "Boxes3D:quaternions",
        "/scene/w0/ep0/plan": "LineStrips3D:strips",
        "/scene/w0/ep0/path/0": "LineStrips3D:strips",
        "/scene/w0/ep0/collisions": "Points3D:positions",
        "/scene/w0/ep0/camera/front": "Transform3D:mat3x3",
        "/scene/w0/ep0/camera/front/image": "EncodedImage:blob",
        "/scene/w0/ep0/camera/front/image/detections": "Points2D:positions",
        "/raster/w0/ep0": "Image:buffer",
        "/signals/speed_mps/w0/ep0": "Scalars:scalars",
        "/signals/steering_rad/w0/ep0": "Scalars:scalars",
        "/signals/controls_n/w0/ep0": "Scalars:scalars",
        "/signals/forces_n/w0/ep0": "SeriesLines:names",
        "/signals/latency_ms/w0/ep0": "Scalars:scalars",
        "/events/w0": "TextLog:text",
        "/episodes/w0/ep0/end": "episode_end",
        "/errors/w0": "error_code",
        "/scene": "AnnotationContext:context",
    }
    for entity, component in expected.items():
        assert component in columns.get(entity, set()), f"{entity} lacks {component}: {columns.get(entity)}"
    assert (
        "/scene/w0/ep0/camera/front/image" in columns
        and "Pinhole:image_from_camera" in columns["/scene/w0/ep0/camera/front/image"]
    )
    # Episode 1 had neither a raster nor a camera (its raster entity holds only the end-of-episode
    # Clear); the escaped world has its own subtree.
    assert "Image:buffer" not in columns.get("/raster/w0/ep1", set())
    assert "/scene/w0/ep1/camera/front" not in columns
    assert any(entity.startswith("/scene/b") and entity.endswith("/ep0/ego") for entity in columns)


def _rows(path: Path, entity: str) -> dict[str, list[object]]:
    """All rows of one entity: column name -> values, in file order (``log_time`` left out: its
    nanosecond timestamps do not convert to datetime)."""
    from rerun.chunk import RrdReader

    rows: dict[str, list[object]] = {}
    for chunk in RrdReader(path).stream().filter(content=[f"+ {entity}"]).to_chunks():
        batch = chunk.to_record_batch()
        for i, name in enumerate(batch.schema.names):
            if name != "log_time":
                rows.setdefault(name, []).extend(batch.column(i).to_pylist())
    return rows


def test_an_episode_is_cleared_on_log_time_only_so_the_step_timeline_still_shows_it(session: Path) -> None:
    """A viewer opens a file at the end of its `step` timeline: the episodes must still be there."""
    from rerun.chunk import RrdReader

    for entity in ("/scene/w0/ep0", "/raster/w0/ep0"):
        chunks = RrdReader(session).stream().filter(content=[f"+ {entity}"]).to_chunks()
        clears = [
            c.to_record_batch().schema.names for c in chunks if "Clear:is_recursive" in c.to_record_batch().schema.names
        ]
        assert len(clears) == 1, entity
        assert "step" not in clears[0] and "sim_time" not in clears[0], f"{entity} is cleared on {clears[0]}"


def test_boxes_and_camera_pose_are_in_the_world_frame(session: Path) -> None:
    agents = _rows(session, "/scene/w0/ep0/agents")
    step = agents["step"].index(5)
    centers, quaternions = np.array(agents["Boxes3D:centers"][step]), np.array(agents["Boxes3D:quaternions"][step])
    np.testing.assert_allclose(centers[:, :2], [(10, 3.5), (20, 3.5), (30, 3.5)])
    # Rotation about +z by the agent's yaw (0.1 i rad): quaternion xyzw = (0, 0, sin(yaw/2), cos(yaw/2)).
    yaw = 2 * np.arctan2(quaternions[:, 2], quaternions[:, 3])
    np.testing.assert_allclose(yaw, [0.1, 0.2, 0.3], atol=1e-6)
    assert agents["Boxes3D:class_ids"][step] == [1, 1, 2]  # car, car, truck

    camera = _rows(session, "/scene/w0/ep0/camera/front")
    step = camera["step"].index(2)
    # Rerun stores mat3x3 column-major; it must be R (camera -> world) of the observation.
    rotation = np.array(camera["Transform3D:mat3x3"][step][0]).reshape(3, 3).T
    pose = _camera(2).pose
    np.testing.assert_allclose(rotation, pose.rotation)
    np.testing.assert_allclose(camera["Transform3D:translation"][step][0], pose.translation_m)


def test_steps_and_collisions_match_the_episode_metrics(session: Path) -> None:
    summary = summarize_recording(session)
    assert summary.has_footer and summary.planners == [PLANNER] and summary.errors == 1
    by_key = {(e.world_id, e.episode_id): e for e in summary.episodes}
    assert sorted(by_key) == sorted((w, e) for w, e, *_ in EPISODES)
    for world_id, episode_id, steps, collisions, _, _ in EPISODES:
        episode = by_key[(world_id, episode_id)]
        assert episode.completed and episode.steps == steps == episode.reported_steps
        assert episode.collisions == episode.reported_collisions
        assert sum(episode.collisions.values()) == sum(len(kinds) for kinds in collisions.values())
        assert (episode.scenario, episode.seed) == (f"scenario-{episode_id}", 100 + episode_id)
    assert by_key[("w0", 0)].collisions == {"front": 1, "side": 1, "rear": 0}
    assert summary.collisions == {"front": 1, "side": 1, "rear": 1}
    assert summary.total_steps == 60


def test_replay_summary_json(session: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    parser = argparse.ArgumentParser()
    configure(parser)
    args = parser.parse_args([str(session), "--summary", "--json", str(tmp_path / "out" / "summary.json")])
    assert args.run(args) == 0
    from server.recording import RecordingSummary

    written = RecordingSummary.model_validate_json((tmp_path / "out" / "summary.json").read_text())
    assert written == summarize_recording(session)
    printed = capsys.readouterr().out
    assert "3 episodes, 60 steps" in printed and "collisions front 1, side 1, rear 1" in printed


def test_raster_composite_paints_agents_and_ego_over_the_map() -> None:
    image = raster_composite(synthetic_raster())
    assert image.shape == (224, 224, 3) and image.dtype == np.uint8
    assert tuple(image[65, 106]) == RASTER_AGENT_RGB and tuple(image[115, 110]) == RASTER_EGO_RGB
    assert tuple(image[10, 110]) == (128, 128, 128) and tuple(image[10, 10]) == (0, 0, 0)


def test_default_path_is_under_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with SessionRecorder(name="demo") as recorder:
        record_episode(recorder, "w0", 0, 3, {}, range(0), False)
    assert recorder.path.parent == Path("runs") and recorder.path.name.endswith("-demo.rrd")
    assert summarize_recording(tmp_path / recorder.path).total_steps == 3


def test_an_episode_known_only_from_its_steps_and_end_is_summarised(tmp_path: Path) -> None:
    """The server may not know scenario and seed before the world's EpisodeEnd: no episode start."""
    path = tmp_path / "no-start.rrd"
    with SessionRecorder(path=path) as recorder:
        for step in range(4):
            obs = observation("w0", 3, step, (CollisionType.REAR,) if step == 2 else ())
            recorder.log_step(obs, action(obs))
        recorder.log_episode_end(
            "w0",
            synthetic.episode_end("w0", 3, 4, "cut-in", 9, {CollisionType.REAR: 1}),
            PLANNER,
        )
    (episode,) = summarize_recording(path).episodes
    assert (episode.scenario, episode.seed, episode.planner, episode.steps) == ("cut-in", 9, PLANNER, 4)
    assert episode.collisions == episode.reported_collisions == {"front": 0, "side": 0, "rear": 1}


# step -> the safety layer's verdict; the other steps pass with 4.0 s to collision
VERDICTS = {
    3: SafetyVerdict(action="replaced", reason="collision", ttc_s=0.8),
    4: SafetyVerdict(action="replaced", reason="collision", ttc_s=0.6),
    7: SafetyVerdict(action="replaced", reason="infeasible: curvature"),
}


def test_the_safety_layers_decision_reason_and_time_to_collision_are_recorded_and_read_back(tmp_path: Path) -> None:
    from server.recording import format_summary

    path = tmp_path / "safety.rrd"
    with SessionRecorder(path=path) as recorder:
        for step in range(10):
            obs = observation("w0", 0, step)
            verdict = VERDICTS.get(step, SafetyVerdict(action="passed", reason="ok", ttc_s=4.0))
            recorder.log_step(obs, action(obs).model_copy(update={"safety": verdict}))
        for step in range(3):  # a world whose server ran no safety layer
            obs = observation("w1", 0, step)
            recorder.log_step(obs, action(obs))
    summary = summarize_recording(path)
    with_layer, without = summary.episodes
    assert with_layer.safety is not None and without.safety is None
    assert (with_layer.safety.steps_checked, with_layer.safety.replaced) == (10, 3)
    assert with_layer.safety.reasons == {"collision": 2, "infeasible: curvature": 1}
    assert with_layer.safety.min_ttc_s == pytest.approx(0.6)
    assert summary.interventions == 3
    assert "safety layer: 3 of 10 plans replaced (collision 2, infeasible: curvature 1)" in format_summary(summary)
    # For people: the time to collision as a series, and an event for each replaced plan.
    ttc = _rows(path, "/signals/safety_ttc_s/w0/ep0")
    assert ttc["step"] == [s for s in range(10) if s != 7]
    events = [t[0] for t in _rows(path, "/events/w0")["TextLog:text"]]
    assert sum("the safety layer replaced the plan" in text for text in events) == 3
    assert any("(collision, time to collision 0.60 s)" in text for text in events)


def test_unknown_viewer_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="viewer"):
        SessionRecorder(path=tmp_path / "x.rrd", viewer="browser")  # type: ignore[arg-type]


def _wait_until(condition: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
    """Poll ``condition`` (the test waits for a child process; it does not time it)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"gave up waiting: {what}"
        time.sleep(0.2)


def _steps_in(path: Path) -> int:
    try:
        return summarize_recording(path).total_steps
    except Exception:  # the copy is still being written, or not created yet
        return -1


def _assert_live_stream_holds(grpc_url: str, steps: int, copy: Path) -> None:
    """A late client of the gRPC proxy (what a viewer is) gets everything sent so far: save a copy."""
    saver = subprocess.Popen(
        [rerun_binary(), "--bind", "127.0.0.1", "--connect", grpc_url, "--save", str(copy)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        _wait_until(lambda: _steps_in(copy) == steps, f"the live stream copy holding {steps} steps")
    finally:
        os.killpg(saver.pid, signal.SIGKILL)  # the `rerun` script and the binary it runs
        saver.wait(timeout=30)


def test_web_viewer_is_on_loopback_gets_the_live_stream_and_the_file_is_still_written(tmp_path: Path) -> None:
    path = tmp_path / "web.rrd"
    with SessionRecorder(path=path, viewer="web") as recorder:
        url = urllib.parse.urlsplit(recorder.viewer_url or "")
        assert (url.scheme, url.hostname) == ("http", "127.0.0.1")
        _wait_until(lambda: listening(url.port or 0), "web viewer listening")
        grpc_url = urllib.parse.parse_qs(url.query)["url"][0]
        assert grpc_url.startswith("rerun+http://127.0.0.1:")
        record_episode(recorder, "w0", 0, 5, {}, range(0), True)
        recorder.flush()
        _assert_live_stream_holds(grpc_url, 5, tmp_path / "live.rrd")
    assert summarize_recording(path).total_steps == 5
    # close() stops the viewer process (not only the `rerun` wrapper script that started it).
    _wait_until(lambda: not listening(url.port or 0), "web viewer stopped after close()")


def test_spawn_streams_to_the_viewer_already_on_its_port(tmp_path: Path) -> None:
    """No display here for a native viewer: a headless gRPC proxy on the port stands in for it."""
    port = free_port()
    proxy = subprocess.Popen(
        [rerun_binary(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        _wait_until(lambda: listening(port), "stand-in viewer listening")
        with SessionRecorder(path=tmp_path / "spawn.rrd", viewer="spawn", spawn_port=port) as recorder:
            record_episode(recorder, "w0", 0, 4, {}, range(0), False)
            recorder.flush()
            _assert_live_stream_holds(f"rerun+http://127.0.0.1:{port}/proxy", 4, tmp_path / "live.rrd")
        assert summarize_recording(tmp_path / "spawn.rrd").total_steps == 4
    finally:
        os.killpg(proxy.pid, signal.SIGKILL)
        proxy.wait(timeout=30)


CRASHING_RUN = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    sys.path.insert(0, {tests!r})
    from test_recording import observation, action, record_episode
    from server.recording import SessionRecorder
    recorder = SessionRecorder(path={path!r})
    record_episode(recorder, "w0", 0, 10, {{3: ("side",)}}, range(0), True)
    for step in range(7):
        obs = observation("w0", 1, step)
        recorder.log_step(obs, action(obs))
    recorder.flush()
    print("flushed", flush=True)
    step = 7
    while True:  # keeps recording until the parent kills it
        obs = observation("w0", 1, step)
        recorder.log_step(obs, action(obs))
        step += 1
        time.sleep(0.01)
""")


def test_recording_of_a_killed_run_reads_back_up_to_the_kill(tmp_path: Path) -> None:
    path = tmp_path / "crashed.rrd"
    script = CRASHING_RUN.format(root=str(REPO_ROOT), tests=str(REPO_ROOT / "tests"), path=str(path))
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "flushed"
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL

    summary = summarize_recording(path)
    assert not summary.has_footer
    first, second = summary.episodes
    assert first.completed and first.steps == 10 and first.collisions["side"] == 1
    assert not second.completed and second.steps >= 7
    # Without its footer the file does not verify; `rerun rrd migrate` rewrites it with one.
    assert rerun_cli("rrd", "verify", str(path)).returncode != 0
    repaired = tmp_path / "repaired.rrd"
    shutil.copy(path, repaired)
    assert rerun_cli("rrd", "migrate", str(repaired)).returncode == 0
    assert rerun_cli("rrd", "verify", str(repaired)).returncode == 0
    assert summarize_recording(repaired).total_steps == summary.total_steps
