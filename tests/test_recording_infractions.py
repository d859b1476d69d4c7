"""Infractions in a real recording: a crafted session on the mock town's map is recorded to an .rrd (the
recorder given each episode's map, as the server gives it), then read back from the file. The ego of episode 0
drives 20 % over the limit and slides onto the verge for steps 30-49: those are events on its timeline at
those steps by those amounts, and `replay --summary` counts them; episode 1 drives clean and has none; episode
2's recorder had no map: its infractions are not measured (not 0)."""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from bcssn_sim.cli.replay import configure
from server.recording import SessionRecorder, summarize_recording
from unity_protocol import synthetic
from unity_protocol.messages import EgoState, Observation
from world.roads import LANE_WIDTH_M, MAIN_COLUMNS, MAIN_ROAD_SPEED_LIMIT_MPS
from world.scenarios import town

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_recording import _rows as rows  # noqa: E402  (every row of an entity, column -> values)

E2_Y = MAIN_COLUMNS["E2"]  # the eastbound outer lane
VERGE_Y = -(2 * LANE_WIDTH_M) + 0.95 - 0.6  # the ego's right corners 0.6 m past the road's edge
ROAD_MAP = town().road_map(("E2_in", "E2_x", "E2_out"))
STEPS = 100
OVER = 1.2 * MAIN_ROAD_SPEED_LIMIT_MPS


def observation(episode_id: int, step: int, speed_mps: float, y_m: float) -> Observation:
    """The ego heading east at ``speed_mps`` (the velocity as the world reports it), at ``y_m``."""
    return Observation(
        world_id="w0",
        episode_id=episode_id,
        step=step,
        sim_time_s=synthetic.STEP_S * step,
        ego=EgoState(
            x_m=-250.0 + speed_mps * synthetic.STEP_S * step, y_m=y_m, yaw_rad=0.0, vx_mps=speed_mps, vy_mps=0.0
        ),
    )


def record(recorder: SessionRecorder, episode_id: int, speed_mps: float, verge: range, with_map: bool) -> None:
    recorder.log_episode_start(
        "w0", episode_id, "crafted", episode_id, "crafted", road_map=ROAD_MAP if with_map else None
    )
    for step in range(STEPS):
        obs = observation(episode_id, step, speed_mps, VERGE_Y if step in verge else E2_Y)
        recorder.log_step(obs, synthetic.action(obs, drive_force_n=0.0, planner_latency_ms=1.0))
    recorder.log_episode_end("w0", synthetic.episode_end("w0", episode_id, STEPS, "crafted", episode_id), "crafted")


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("infractions") / "session.rrd"
    with SessionRecorder(path=path, name="infractions") as recorder:
        record(recorder, 0, OVER, range(30, 50), with_map=True)
        record(recorder, 1, 12.0, range(0), with_map=True)
        record(recorder, 2, OVER, range(30, 50), with_map=False)
    return path


def first(values: object) -> object:
    return values[0] if isinstance(values, list) else values


def test_off_road_and_speeding_are_rows_at_their_steps_with_their_amounts(session: Path) -> None:
    found = rows(session, "/episodes/w0/ep0/infractions")
    events = [
        {
            name[len("infraction_") :]: first(values[i])
            for name, values in found.items()
            if name.startswith("infraction_")
        }
        | {"step": found["step"][i]}
        for i in range(len(found["step"]))
    ]
    by_kind = {e["kind"]: e for e in events}
    assert sorted(by_kind) == ["off_lane", "off_road", "speeding"], events  # velocity as reported: no jolt
    off_road, speeding = by_kind["off_road"], by_kind["speeding"]
    assert (off_road["step"], off_road["first_step"], off_road["last_step"]) == (30, 30, 49)
    assert off_road["amount"] == pytest.approx(0.6, abs=0.01) and off_road["unit"] == "m"
    assert off_road["seconds"] == pytest.approx(2.0) and off_road["y_m"] == pytest.approx(VERGE_Y)
    assert -250.0 + OVER * 0.1 * 30 <= off_road["x_m"] <= -250.0 + OVER * 0.1 * 49
    assert (speeding["step"], speeding["first_step"], speeding["last_step"]) == (0, 0, 99)
    assert speeding["amount"] == pytest.approx(0.2 * MAIN_ROAD_SPEED_LIMIT_MPS, abs=1e-6)
    assert speeding["unit"] == "m/s" and speeding["seconds"] == pytest.approx(10.0)
    (driving,) = rows(session, "/episodes/w0/ep0/driving")["driving_terms"]
    terms = json.loads(str(first(driving)))
    assert terms["off_road_s"] == pytest.approx(off_road["seconds"]) and terms["speeding_s"] == pytest.approx(10.0)


def test_each_infraction_is_an_event_and_a_marker_on_the_egos_timeline(session: Path) -> None:
    log = rows(session, "/events/w0")
    warnings = [
        (step, first(text))
        for step, text, level in zip(log["step"], log["TextLog:text"], log["TextLog:level"], strict=True)
        if first(level) == "WARN"
    ]
    assert [step for step, text in warnings if "off_road" in text] == [30]
    assert [step for step, text in warnings if "speeding" in text] == [0]
    (off_road,) = [text for _, text in warnings if "off_road" in text]
    assert "episode 0 off_road steps 30-49: 0.60 m" in off_road and "2.0 s" in off_road
    assert not any("episode 1 " in text or "episode 2 " in text for _, text in warnings)

    markers = rows(session, "/scene/w0/ep0/infractions")
    assert markers["step"] == [0, 30]  # one marker row per step that starts infractions, with all so far
    positions = np.array(markers["Points3D:positions"][1])
    assert len(positions) == 3  # speeding (step 0), then off-road and off-lane (step 30)
    assert positions[-1][1] == pytest.approx(VERGE_Y)
    for clean_or_unmapped in (1, 2):
        assert not rows(session, f"/scene/w0/ep{clean_or_unmapped}/infractions").get("Points3D:positions")


def test_replay_summary_counts_them_per_episode_and_a_clean_one_has_none(
    session: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    summary = summarize_recording(session)
    by_episode = {e.episode_id: e for e in summary.episodes}
    dirty, clean, unmapped = by_episode[0].infractions, by_episode[1].infractions, by_episode[2].infractions
    assert dirty is not None and clean is not None and unmapped is None
    assert {k: n for k, n in dirty.items() if n} == {"off_road": 1, "off_lane": 1, "speeding": 1}
    assert not any(clean.values()) and set(clean) == set(dirty)
    assert by_episode[0].infraction_seconds is not None
    assert by_episode[0].infraction_seconds["off_road"] == pytest.approx(2.0)
    assert summary.infractions["off_road"] == 1 and summary.infractions["speeding"] == 1

    parser = argparse.ArgumentParser()
    configure(parser)
    out = tmp_path / "summary.json"
    args = parser.parse_args([str(session), "--summary", "--json", str(out)])
    assert args.run(args) == 0
    lines = capsys.readouterr().out.splitlines()
    episode_lines = {int(line.split()[1]): line for line in lines if line.startswith("w0 ")}
    assert episode_lines[0].endswith("yes  off_road 1, off_lane 1, speeding 1")
    assert episode_lines[1].endswith("yes  none") and episode_lines[2].endswith("yes  -")
    assert "infractions: off_road 1, off_lane 1, speeding 1 (2 of 3 episodes measured)" in lines
    written = json.loads(out.read_text())
    assert written["episodes"][0]["infractions"]["off_road"] == 1 and written["episodes"][2]["infractions"] is None
