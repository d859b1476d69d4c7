"""An episode's infractions as events (model.evaluation.infractions), on the crafted traces of
test_driving_metrics: the right kind at the right steps by the right amount, and for every kind the events'
seconds are the per-episode term's (the at-fault collisions: their count)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from model.evaluation.driving import COMFORT_LIMITS, EpisodeTrace, driving_terms
from model.evaluation.infractions import (
    INFRACTION_KINDS,
    Infraction,
    infraction_counts,
    infraction_seconds,
    infractions,
    term_seconds,
)
from unity_protocol.messages import CollisionType
from world.roads import LANE_WIDTH_M, MAIN_ROAD_SPEED_LIMIT_MPS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_driving_metrics import (  # noqa: E402
    DT,
    E1_Y,
    E2_Y,
    _lane_change,
    _side_by_side,
    cruise,
    trace,
)

VERGE_Y = -(2 * LANE_WIDTH_M) + 0.95 - 0.6  # the ego's right corners 0.6 m past the road's edge


def verge_and_speeding() -> EpisodeTrace:
    """20 % over the limit for 10 s; from step 30 to 49 the box slides onto the verge (heading along the road)."""
    y = np.full(100, E2_Y)
    y[30:50] = VERGE_Y
    return trace(cruise(1.2 * MAIN_ROAD_SPEED_LIMIT_MPS), y, yaw=np.zeros(100))


def bang_bang() -> EpisodeTrace:
    accel = np.where((np.arange(100) // 5) % 2 == 0, 3.0, -3.0)
    return trace(-250.0 + np.cumsum(10.0 + np.cumsum(accel) * DT) * DT, np.full(100, E2_Y))


def stopped_car_ahead() -> EpisodeTrace:
    stopped = {"xy": np.tile([-200.0, E2_Y], (30, 1)), "velocity": np.zeros((30, 2)), "yaw": np.zeros(30)}
    return trace(cruise(10.0, 3.0, x0=-220.0), np.full(30, E2_Y), [{**stopped, "track_id": 1}])


def swerve_into_a_car() -> EpisodeTrace:
    swerve = np.full(60, E2_Y)
    swerve[20:] = E2_Y + np.minimum(1.0, np.arange(40) / 10.0) * 2.0
    return _side_by_side(swerve, np.full(60, E1_Y), 30)


def rear_ended_while_stopped() -> EpisodeTrace:
    follower_x = -60.0 - 4.5 - 10.0 + 5.0 * DT * np.arange(50)
    follower = {
        "xy": np.stack([follower_x, np.full(50, E2_Y)], 1),
        "velocity": np.tile([5.0, 0.0], (50, 1)),
        "yaw": np.zeros(50),
        "track_id": 7,
    }
    hit = int(np.argmax(follower_x + 2.25 > -60.0 - 2.25))
    return trace(np.full(50, -60.0), np.full(50, E2_Y), [follower], ((hit, 7, CollisionType.REAR),))


def drift_onto_the_line() -> EpisodeTrace:
    drift = np.full(120, E2_Y)
    drift[20:60] = E2_Y + 1.0
    return trace(cruise(12.0, 12.0), drift)


CRAFTED = {
    "clean": lambda: trace(cruise(12.0), np.full(100, E2_Y)),
    "verge_and_speeding": verge_and_speeding,
    "lane_change": lambda: trace(cruise(12.0, 12.0), _lane_change(4.0)),
    "drift": drift_onto_the_line,
    "just_over_the_limit": lambda: trace(cruise(MAIN_ROAD_SPEED_LIMIT_MPS + 0.1), np.full(100, E2_Y)),
    "bang_bang": bang_bang,
    "wrong_way": lambda: trace(cruise(-10.0, 5.0, x0=-100.0), np.full(50, E2_Y)),
    "stopped_facing_the_wrong_way": lambda: trace(np.full(30, -100.0), np.full(30, E2_Y), yaw=np.full(30, np.pi)),
    "stopped_car_ahead": stopped_car_ahead,
    "swerve": swerve_into_a_car,
    "rear_ended_while_stopped": rear_ended_while_stopped,  # a collision, not the ego's: no infraction
}


def of_kind(events: list[Infraction], kind: str) -> list[Infraction]:
    return [e for e in events if e.kind == kind]


@pytest.mark.parametrize("name", CRAFTED)
def test_the_events_last_what_the_episodes_terms_say(name: str):
    crafted = CRAFTED[name]()
    events, terms = infractions(crafted), driving_terms(crafted)
    seconds, expected = infraction_seconds(events), term_seconds(terms)
    assert set(seconds) == set(expected) == set(INFRACTION_KINDS)
    counts = infraction_counts(events)
    for kind in INFRACTION_KINDS:
        if kind == "at_fault_collision":
            assert counts[kind] == (expected[kind] or 0), name
        else:
            assert seconds[kind] == pytest.approx(expected[kind] or 0.0, abs=1e-9), f"{name}: {kind}"
    for event in events:  # runs within the episode, the peak inside, where = the ego at the peak
        assert 0 <= event.first_step <= event.peak_step <= event.last_step < crafted.steps
        assert (event.x_m, event.y_m) == tuple(crafted.ego_xy_m[event.peak_step])
    assert [(e.first_step, INFRACTION_KINDS.index(e.kind)) for e in events] == sorted(
        (e.first_step, INFRACTION_KINDS.index(e.kind)) for e in events
    )


def test_a_clean_drive_has_no_infraction():
    assert infractions(CRAFTED["clean"]()) == []
    assert infractions(rear_ended_while_stopped()) == []  # hit while stopped: not at fault
    assert infractions(CRAFTED["lane_change"]()) == []  # a smooth lane change is none


def test_off_road_and_speeding_are_events_at_their_steps_by_how_much():
    events = infractions(verge_and_speeding())
    # the trace's velocity is the positions' gradient: the sideways slide is a jolt too (comfort)
    assert {e.kind for e in events} == {"off_lane", "off_road", "speeding", "comfort"}
    (off_road,) = of_kind(events, "off_road")
    assert (off_road.first_step, off_road.last_step) == (30, 49) and off_road.seconds == pytest.approx(2.0)
    assert off_road.amount == pytest.approx(0.6, abs=0.01) and off_road.unit == "m"
    assert off_road.y_m == pytest.approx(VERGE_Y)
    (speeding,) = of_kind(events, "speeding")
    assert (speeding.first_step, speeding.last_step) == (0, 99) and speeding.unit == "m/s"
    # at the verge's edges the sideways slide adds to the speed: the steady drive's excess is the 20 %
    steady = infractions(trace(cruise(1.2 * MAIN_ROAD_SPEED_LIMIT_MPS), np.full(100, E2_Y)))
    (only,) = steady
    assert only.kind == "speeding" and only.amount == pytest.approx(0.2 * MAIN_ROAD_SPEED_LIMIT_MPS, abs=1e-6)


def test_wrong_way_comfort_time_to_collision_and_fault_are_events():
    (wrong,) = of_kind(infractions(CRAFTED["wrong_way"]()), "wrong_way")  # and off its (no aligned) lane
    assert wrong.kind == "wrong_way" and (wrong.first_step, wrong.last_step) == (0, 49)
    assert wrong.amount == pytest.approx(10.0 * 5.0 - 1.0, abs=0.5)  # metres against the lane (the last step: 0)

    comfort = of_kind(infractions(bang_bang()), "comfort")
    assert len(comfort) >= 2
    assert any(e.unit == "m/s^3" and e.amount > COMFORT_LIMITS["max_abs_lon_jerk_mps3"] for e in comfort)

    (ttc,) = of_kind(infractions(stopped_car_ahead()), "low_ttc")
    assert ttc.amount == pytest.approx(0.1) and ttc.amount < 0.95 and ttc.unit == "s"
    assert ttc.first_step == 7  # 1.6 s ahead at step 0, 0.1 s sooner each step: 0.9 s at step 7

    (fault,) = of_kind(infractions(swerve_into_a_car()), "at_fault_collision")
    assert fault.first_step == fault.last_step == 30 and fault.seconds == 0.0
    assert fault.amount == pytest.approx(10.0, abs=0.5) and "side" in fault.detail


def test_the_drift_is_off_lane_and_its_amount_is_its_seconds():
    (drift,) = of_kind(infractions(drift_onto_the_line()), "off_lane")
    assert drift.amount == pytest.approx(drift.seconds) and drift.seconds == pytest.approx(4.0, abs=0.25)
