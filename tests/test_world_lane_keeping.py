"""The open-loop lane-keeping probe tells a planner that steers back to its lane from one that ignores it."""

import json

import pytest

from bcssn_sim.cli import main
from model.planners.constant_velocity import ConstantVelocityPlanner
from model.planners.expert import ExpertPlanner
from world.lane_keeping import lane_keeping_response


def test_the_expert_steers_back_towards_its_lane_centre():
    response = lane_keeping_response(ExpertPlanner(), episodes=5)
    assert response.samples == 5 * 15
    assert response.offset_gain < -0.4  # pushed 1 m left: plans at least 0.4 m back to the right within 1.2 s
    assert response.heading_gain_per_rad < -5.0  # turned left: plans to the right of straight ahead
    assert abs(response.bias_m) < 0.1


def test_constant_velocity_ignores_the_lane():
    response = lane_keeping_response(ConstantVelocityPlanner(), episodes=2)
    assert response.offset_gain == pytest.approx(0.0, abs=1e-6)
    assert response.heading_gain_per_rad == pytest.approx(0.0, abs=1e-6)


def test_cli_writes_the_fit(tmp_path, capsys):
    out = tmp_path / "lk.json"
    assert main(["lane-keeping", "--planner", "expert", "--episodes", "2", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert (
        record["planner"] == "expert"
        and record["episodes"] == 2
        and record["samples"] == 30
        and record["offset_gain"] < -0.4
    )
    assert "offset_m" in capsys.readouterr().out


def test_the_shipped_bcssn_keeps_its_lane():
    """A checkpoint whose plans ignore the lane drifts out of it in closed loop (results/table1-reading.md)."""
    from model.planners.learned import NetworkPlanner

    response = lane_keeping_response(NetworkPlanner(), episodes=5)
    assert response.offset_gain < -0.2
    assert response.heading_gain_per_rad < -5.0
