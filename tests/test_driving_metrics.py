"""Driving quality beyond collisions (model.evaluation.driving) on crafted episodes: traces written by hand on
the mock town's map, each built so that exactly one metric should move, and closed-loop episodes of planners
that stand still. Each test fails when its metric is wrong (checked by breaking each one)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from model.evaluation.driving import (
    COMFORT_LIMITS,
    NO_TRAFFIC_LIGHTS,
    EpisodeTrace,
    TimeToCollision,
    TraceContext,
    driving_terms,
    metric_factory,
)
from model.evaluation.driving_summary import BOOTSTRAP_RESAMPLES, DrivingSummary, bootstrap_mean
from model.evaluation.result import EvalResult, RunSettings
from model.evaluation.table import markdown, table
from model.scene import AGENT_CLASSES
from unity_protocol.messages import CollisionType
from world.loop import run_local_episode
from world.roads import LANE_WIDTH_M, MAIN_COLUMNS, MAIN_ROAD_SPEED_LIMIT_MPS
from world.scenarios import town
from world.sim import MockWorld

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
from standstill_planner import StandStillPlanner  # noqa: E402

DT = 0.1
E2_Y = MAIN_COLUMNS["E2"]  # the ego's lane (eastbound, outer): y = -5.25
E1_Y = MAIN_COLUMNS["E1"]  # the lane to its left
ROAD_MAP = town().road_map(("E2_in", "E2_x", "E2_out"))


def trace(
    x: np.ndarray,
    y: np.ndarray,
    agents: list[dict] | None = None,
    collisions: tuple[tuple[int, int, CollisionType], ...] = (),
    road_map=ROAD_MAP,
    yaw: np.ndarray | None = None,
) -> EpisodeTrace:
    """A trace of the ego through positions (x, y) at 0.1 s (velocity, and yaw unless given, from the
    differences) and agents given as {"xy": (T, 2), "velocity": (T, 2), "yaw": (T,), "track_id": int, "label": str}."""
    xy = np.stack([x, y], axis=1).astype(np.float64)
    velocity = np.gradient(xy, DT, axis=0)
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    if yaw is None:
        yaw = np.where(speed > 1e-3, np.arctan2(velocity[:, 1], velocity[:, 0]), 0.0)
    steps, agents = len(x), agents or []

    def per_step(key, default):
        return tuple(
            np.array([a[key][t] if key in ("xy", "velocity", "yaw") else a.get(key, default) for a in agents])
            .astype(np.float64 if key != "track_id" else np.int64)
            .reshape((len(agents), 2) if key in ("xy", "velocity") else (len(agents),))
            for t in range(steps)
        )

    return EpisodeTrace(
        sim_time_s=DT * np.arange(steps),
        ego_xy_m=xy,
        ego_yaw_rad=yaw,
        ego_velocity_mps=velocity,
        ego_yaw_rate_radps=np.gradient(np.unwrap(yaw), DT),
        ego_extent_m=np.array([4.5, 1.9]),
        agents_xy_m=per_step("xy", None),
        agents_yaw_rad=per_step("yaw", None),
        agents_extent_m=tuple(np.tile([4.5, 1.9], (len(agents), 1)) for _ in range(steps)),
        agents_velocity_mps=per_step("velocity", None),
        agents_track_id=per_step("track_id", 0),
        agents_class=tuple(
            np.array([AGENT_CLASSES.index(a.get("label", "car")) for a in agents]) for _ in range(steps)
        ),
        collisions=collisions,
        road_map=road_map,
    )


def cruise(speed_mps: float, seconds: float = 10.0, x0: float = -250.0) -> np.ndarray:
    return x0 + speed_mps * DT * np.arange(int(round(seconds / DT)))


def test_lane_centre_at_the_limit_is_clean():
    terms = driving_terms(trace(cruise(12.0), np.full(100, E2_Y)))
    assert terms.off_road_s == 0 and terms.off_lane_s == 0 and terms.wrong_way_s == 0 and terms.speeding_s == 0
    assert terms.route_completion == pytest.approx(12.0 * 9.9 / (MAIN_ROAD_SPEED_LIMIT_MPS * 10.0), abs=0.01)
    assert terms.comfortable == 1.0 and terms.nuplan_score == pytest.approx((5 * 12 / 13.9 + 5 + 4 + 2) / 16, abs=0.01)


def test_a_corner_on_the_verge_accrues_off_road_seconds():
    y = np.full(100, E2_Y)
    y[30:50] = -(2 * LANE_WIDTH_M) + 0.95 - 0.6  # the right corners 0.6 m past the road's edge, for 2 s
    heading_east = np.zeros(100)  # the box slides sideways, its heading along the road
    terms = driving_terms(trace(cruise(12.0), y, yaw=heading_east))
    assert terms.off_road_s == pytest.approx(2.0, abs=0.15)
    assert terms.nuplan_multipliers["drivable_area"] == 0.0 and terms.nuplan_score == 0.0
    inside = y.copy()
    inside[30:50] = -(2 * LANE_WIDTH_M) + 0.95 + 0.1  # inside the edge: not off-road
    assert driving_terms(trace(cruise(12.0), inside, yaw=heading_east)).off_road_s == 0.0


def test_a_speed_plan_20_percent_over_the_limit_accrues_speed_excess():
    over = 1.2 * MAIN_ROAD_SPEED_LIMIT_MPS
    terms = driving_terms(trace(cruise(over), np.full(100, E2_Y)))
    assert terms.speeding_s == pytest.approx(10.0, abs=0.15)
    assert terms.speed_excess_mean_mps == pytest.approx(0.2 * MAIN_ROAD_SPEED_LIMIT_MPS, abs=0.05)
    assert terms.speed_limit_score == 0.0  # 2.78 m/s over, the whole time: past nuPlan's 2.23 m/s
    five_percent = driving_terms(trace(cruise(1.05 * MAIN_ROAD_SPEED_LIMIT_MPS), np.full(100, E2_Y)))
    assert five_percent.speed_limit_score == pytest.approx(1 - 0.05 * MAIN_ROAD_SPEED_LIMIT_MPS / 2.23, abs=0.02)
    at_limit = driving_terms(trace(cruise(MAIN_ROAD_SPEED_LIMIT_MPS), np.full(100, E2_Y)))
    assert at_limit.speeding_s == 0.0 and at_limit.speed_limit_score == 1.0


def test_being_rear_ended_while_stopped_is_not_at_fault():
    """The ego waits (as at a red light: this world has none yet, so that term is not measured) and a car
    runs into its rear."""
    steps = 50
    follower_x = -60.0 - 4.5 - 10.0 + 5.0 * DT * np.arange(steps)
    follower = {
        "xy": np.stack([follower_x, np.full(steps, E2_Y)], 1),
        "velocity": np.tile([5.0, 0.0], (steps, 1)),
        "yaw": np.zeros(steps),
        "track_id": 7,
    }
    hit = int(np.argmax(follower_x + 2.25 > -60.0 - 2.25))
    terms = driving_terms(
        trace(np.full(steps, -60.0), np.full(steps, E2_Y), [follower], ((hit, 7, CollisionType.REAR),))
    )
    (fault,) = terms.collision_faults
    assert fault.kind == "stopped_ego" and not fault.at_fault
    assert terms.at_fault_collisions == 0 and terms.nuplan_multipliers["no_at_fault_collisions"] == 1.0
    assert terms.red_lights_run is None and terms.not_measured["red_lights_run"] == NO_TRAFFIC_LIGHTS


def _side_by_side(ego_y: np.ndarray, other_y: np.ndarray, hit: int) -> EpisodeTrace:
    steps = len(ego_y)
    x = cruise(10.0, steps * DT)
    other = {
        "xy": np.stack([x, other_y], 1),
        "velocity": np.tile([10.0, 0.0], (steps, 1)),
        "yaw": np.zeros(steps),
        "track_id": 3,
    }
    return trace(x, ego_y, [other], ((hit, 3, CollisionType.SIDE),))


def test_a_swerve_into_an_adjacent_car_is_at_fault_and_being_cut_into_is_not():
    steps, hit = 60, 30
    swerve = np.full(steps, E2_Y)
    swerve[20:] = E2_Y + np.minimum(1.0, (np.arange(steps - 20)) / 10.0) * 2.0  # 2 m to the left in 1 s
    terms = driving_terms(_side_by_side(swerve, np.full(steps, E1_Y), hit))
    (fault,) = terms.collision_faults
    assert fault.kind == "active_lateral" and fault.at_fault and terms.nuplan_score == 0.0
    cut_in = np.full(steps, E1_Y)
    cut_in[20:] = E1_Y - np.minimum(1.0, (np.arange(steps - 20)) / 10.0) * 2.0  # the other car comes across
    (fault,) = driving_terms(_side_by_side(np.full(steps, E2_Y), cut_in, hit)).collision_faults
    assert fault.kind == "active_lateral" and not fault.at_fault


def _lane_change(seconds: float) -> np.ndarray:
    t = DT * np.arange(120)
    phase = np.clip((t - 2.0) / seconds, 0.0, 1.0)
    return E2_Y + LANE_WIDTH_M * 0.5 * (1 - np.cos(np.pi * phase))


def test_a_smooth_lane_change_is_comfortable_and_a_lane_change_not_an_off_lane_stretch():
    terms = driving_terms(trace(cruise(12.0, 12.0), _lane_change(4.0)))
    assert terms.comfortable == 1.0 and terms.comfort_within_fraction == 1.0
    assert terms.off_lane_s == 0.0 and terms.off_road_s == 0.0
    # onto the line and back: the same stretch across lanes is not explained by a lane change
    drift = np.full(120, E2_Y)
    drift[20:60] = E2_Y + 1.0
    assert driving_terms(trace(cruise(12.0, 12.0), drift)).off_lane_s == pytest.approx(4.0, abs=0.25)


def test_a_bang_bang_controller_is_not_comfortable():
    accel = np.where((np.arange(100) // 5) % 2 == 0, 3.0, -3.0)  # +-3 m/s^2, switched every 0.5 s
    speed = 10.0 + np.cumsum(accel) * DT
    x = -250.0 + np.cumsum(speed) * DT
    terms = driving_terms(trace(x, np.full(100, E2_Y)))
    assert terms.comfortable == 0.0 and terms.comfort_within_fraction < 0.5
    assert (terms.max_lon_accel_mps2 or 0) > COMFORT_LIMITS["max_lon_accel_mps2"]
    assert (terms.max_abs_lon_jerk_mps3 or 0) > COMFORT_LIMITS["max_abs_lon_jerk_mps3"]


def test_driving_against_the_lanes_direction_is_wrong_way():
    terms = driving_terms(trace(cruise(-10.0, 5.0, x0=-100.0), np.full(50, E2_Y)))
    assert terms.wrong_way_s == pytest.approx(5.0, abs=0.15) and terms.wrong_way_max_1s_m == pytest.approx(
        10.0, abs=0.5
    )
    assert terms.nuplan_multipliers["driving_direction"] == 0.0


def test_time_to_collision_with_a_stopped_car_ahead():
    stopped = {
        "xy": np.tile([-200.0, E2_Y], (30, 1)),
        "velocity": np.zeros((30, 2)),
        "yaw": np.zeros(30),
        "track_id": 1,
    }
    approach = trace(cruise(10.0, 3.0, x0=-220.0), np.full(30, E2_Y), [stopped])
    ttc = TimeToCollision.per_step(TraceContext(approach))
    # bumpers 20 - 4.5 = 15.5 m apart at 10 m/s: the boxes first overlap 1.6 s ahead, then 0.1 s sooner each step
    assert ttc[0] == pytest.approx(1.6) and ttc[5] == pytest.approx(1.1)
    early = driving_terms(trace(cruise(10.0, 0.5, x0=-220.0), np.full(5, E2_Y), [stopped]))
    assert early.min_ttc_s == pytest.approx(1.2) and early.ttc_within_bound == 1.0
    late = driving_terms(approach)
    assert late.min_ttc_s is not None and late.min_ttc_s < 0.95 and late.ttc_within_bound == 0.0
    # a faster car closing from behind: not ahead of the ego (it is the follower's to avoid), not measured
    behind = {**stopped, "xy": np.tile([-232.0, E2_Y], (30, 1)), "velocity": np.tile([15.0, 0.0], (30, 1))}
    assert np.isinf(
        TimeToCollision.per_step(TraceContext(trace(cruise(10.0, 3.0, x0=-220.0), np.full(30, E2_Y), [behind])))
    ).all()


def test_without_a_route_the_route_terms_are_not_measured_and_every_metric_is_registered():
    from dataclasses import replace

    no_route = driving_terms(trace(cruise(12.0), np.full(100, E2_Y), road_map=replace(ROAD_MAP, route=())))
    assert no_route.route_completion is None and "no route" in no_route.not_measured["route_completion"]
    assert no_route.nuplan_score is None and no_route.carla_driving_score is None
    for name in ("route", "lanes", "speed_limit", "rules", "comfort", "ttc", "fault"):
        assert metric_factory(name).name == name


def test_the_summary_bootstraps_a_seeded_interval_and_never_reports_unmeasured_terms_as_zero():
    values = [0.1, 0.5, 0.9, 0.4]
    first, again = bootstrap_mean(values), bootstrap_mean(values)
    assert first == again and first.ci95_low < first.mean < first.ci95_high and first.episodes == 4
    assert BOOTSTRAP_RESAMPLES >= 1000
    world = MockWorld()
    episodes = [run_local_episode(world, StandStillPlanner(), "lead_brake", seed, seed) for seed in range(2)]
    summary = DrivingSummary.of(episodes)
    assert summary is not None
    red = summary.terms["red_lights_run"]
    assert red.mean is None and red.not_measured == NO_TRAFFIC_LIGHTS
    assert NO_TRAFFIC_LIGHTS in markdown(
        table([EvalResult.build("standstill", RunSettings(scenario="lead_brake", seed=0), episodes)], metrics=True)
    )


def test_a_planner_that_stands_still_gets_no_route_completion_and_a_low_score_with_no_collisions():
    world = MockWorld()
    metrics = run_local_episode(world, StandStillPlanner(), "lead_brake", 3, 0)
    assert sum(metrics.collisions.values()) == 0
    driving = metrics.driving
    assert driving is not None and driving.route_completion is not None
    assert driving.route_completion < 0.1 and driving.nuplan_multipliers["making_progress"] == 0.0
    assert driving.nuplan_score == 0.0 and (driving.carla_driving_score or 0) < 0.1


def test_an_old_result_without_driving_terms_is_still_read_and_reported(tmp_path: Path):
    world = MockWorld()
    episodes = [run_local_episode(world, StandStillPlanner(), "lead_brake", 0, 0)]
    data = json.loads(EvalResult.build("old", RunSettings(scenario="lead_brake", seed=0), episodes).model_dump_json())
    data.pop("driving")
    for episode in data["episodes"]:
        episode.pop("driving")
    (tmp_path / "old.json").write_text(json.dumps(data))
    old = EvalResult.read(tmp_path / "old.json")
    assert old.driving is None
    assert "old" in markdown(table([old], metrics=True, by_scenario=True))


@pytest.mark.slow
def test_eval_tells_a_planner_that_stands_still_from_bcssn(tmp_path: Path):
    """The done-when line of issue 29: a plug-in that stands still and the shipped BCSSN, both through
    ``bcssn-sim eval`` over a real server, told apart by route completion and score with non-overlapping
    intervals; ``report --metrics`` prints every term."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    results = []
    for planner in ("standstill_planner:stand_still", "bcssn"):
        out = tmp_path / f"{planner.split(':')[0]}.json"
        run = subprocess.run(
            [sys.executable, "-m", "bcssn_sim.cli", "eval", "--planner", planner, "--episodes", "5", "--no-record"]
            + ["--json", str(out)],
            capture_output=True,
            text=True,
            timeout=600,
            env=env,
        )
        assert run.returncode == 0, run.stderr[-2000:]
        results.append(EvalResult.read(out))
    still, bcssn = (r.driving for r in results)
    assert still is not None and bcssn is not None
    for term in ("route_completion", "carla_driving_score", "nuplan_score"):
        assert not still.terms[term].overlaps(bcssn.terms[term]), (term, still.terms[term], bcssn.terms[term])
        assert (still.terms[term].mean or 0) < (bcssn.terms[term].mean or 0)
    report = subprocess.run(
        [
            sys.executable,
            "-m",
            "bcssn_sim.cli",
            "report",
            *(str(tmp_path / f) for f in ("standstill_planner.json", "bcssn.json")),
        ]
        + ["--out", str(tmp_path / "table"), "--metrics"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert report.returncode == 0, report.stderr
    assert "route completion [95% CI]" in report.stdout and "nuPlan weighted: progress" in report.stdout
