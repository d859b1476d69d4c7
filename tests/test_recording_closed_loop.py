"""A real closed-loop session (server and mock world as processes) recorded to .rrd and read back:
what the file holds agrees with the world's own metrics, and `rerun rrd verify` accepts it."""

import subprocess
import sys
from pathlib import Path

import pytest
from child_processes import demo_command

from model.evaluation.result import EvalResult
from server.recording import summarize_recording


def test_a_demo_session_is_recorded_and_reads_back_with_the_worlds_metrics(tmp_path):
    rrd, metrics_path = tmp_path / "session.rrd", tmp_path / "metrics.json"
    flags = ["--seed", "3", "--worlds", "1", "--record", str(rrd), "--json", str(metrics_path)]
    subprocess.run(demo_command("constant-velocity", "lead_brake", 2, *flags), check=True, timeout=240)
    metrics = EvalResult.read(metrics_path)
    summary = summarize_recording(rrd)
    assert metrics.safety_layer is False and metrics.layer_replacements() is None  # the server said: no layer

    assert summary.has_footer
    assert summary.planners == ["constant-velocity"]
    assert [(e.scenario, e.seed, e.completed) for e in summary.episodes] == [
        ("lead_brake", 3, True),
        ("lead_brake", 4, True),
    ]
    assert summary.total_steps == metrics.steps
    recorded = {kind: summary.collisions.get(kind, 0) for kind in ("front", "side", "rear")}
    rates = metrics.collisions_per_1000_miles
    assert recorded == {kind: getattr(rates, kind).count for kind in ("front", "side", "rear")}
    assert recorded["front"] >= 1, "constant velocity into a braking lead car must be recorded as a front collision"
    # the server gave the recorder each episode's map: its worker computed the infractions from what the world sent,
    # and the at-fault collisions among them are the ones eval's own terms count
    for episode, outcome in zip(summary.episodes, metrics.episodes, strict=True):
        assert episode.infractions is not None and outcome.driving is not None
        assert episode.infractions["at_fault_collision"] == outcome.driving.at_fault_collisions
    assert summary.infractions["at_fault_collision"] >= 1
    rerun = Path(sys.executable).with_name("rerun")
    verify = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr


@pytest.mark.slow
def test_the_safety_layers_verdicts_are_recorded_and_read_back_as_the_worlds_interventions(tmp_path):
    """Constant velocity into a braking lead car: the safety layer must step in, and the recording says
    how often and why, as many times as eval's JSON counts interventions."""
    rrd, metrics_path = tmp_path / "safety.rrd", tmp_path / "metrics.json"
    flags = ["--safety", "--seed", "3", "--worlds", "1", "--record", str(rrd), "--json", str(metrics_path)]
    subprocess.run(demo_command("constant-velocity", "lead_brake", 1, *flags), check=True, timeout=240)
    metrics = EvalResult.read(metrics_path)
    (episode,) = summarize_recording(rrd).episodes
    assert metrics.interventions_per_1000_miles is not None and metrics.safety_layer is True
    interventions = metrics.interventions_per_1000_miles.count
    assert interventions > 0
    assert episode.safety is not None and episode.safety.steps_checked == episode.steps == metrics.steps
    assert episode.safety.replaced == interventions
    assert sum(episode.safety.reasons.values()) == interventions
    assert episode.safety.min_ttc_s is not None and episode.safety.min_ttc_s >= 0
