"""The scenario suite: registry name -> factory(seed) -> Scenario (typed data, no behaviour).

Every scenario happens on ``roads.build_town()``; its parameters are drawn from ranges with a
``numpy.random.Generator`` seeded by the episode's seed, so an episode is a pure function of
(scenario, seed). Events that must meet the ego (a cut-in, a car running its stop line) are placed from the
ego's initial speed, which every planner starts with, so each planner meets the same situation.
"""

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import count

import numpy as np

from model.driver_model import DriverParams
from model.polyline import Path, project
from unity_protocol.messages import Environment, VehicleParams
from world.roads import (
    LANE_WIDTH_M,
    MAIN_COLUMNS,
    MAIN_ROAD_SPEED_LIMIT_MPS,
    SIDE_ROAD_SPEED_LIMIT_MPS,
    RoadNetwork,
    build_town,
    column_lanes,
)
from world.traffic import AgentSpec, AgentTable, HardBrake, LaneChange

EGO_LENGTH_M = VehicleParams().length_m
EGO_WIDTH_M = VehicleParams().width_m


@dataclass(frozen=True)
class Scenario:
    """The ego starts at arc length ``ego_s0_m`` on its route's path at ``ego_speed0_mps``, heading along it."""

    name: str
    seed: int
    duration_s: float
    route: tuple[str, ...]  # lane ids
    ego_path: Path
    ego_s0_m: float
    ego_speed0_mps: float
    agents: tuple[AgentSpec, ...]
    environment: Environment
    # The agents as traffic's arrays, built with the scenario and kept as long as it. Not a cached_property:
    # Python 3.11's holds one lock for every instance, on which the worlds of a process queued (64-world profile).
    agent_table: AgentTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "agent_table", AgentTable.of(self.agents))


@lru_cache(maxsize=1)
def town() -> RoadNetwork:
    return build_town()


def _environment(rng: np.random.Generator) -> Environment:
    """Breeze from any direction and a gentle grade (for the dynamic ego model)."""
    wind_speed, wind_dir = rng.uniform(0.0, 6.0), rng.uniform(-np.pi, np.pi)
    return Environment(
        wind_x_mps=wind_speed * np.cos(wind_dir),
        wind_y_mps=wind_speed * np.sin(wind_dir),
        road_grade_rad=rng.uniform(-0.04, 0.04),
    )


def _driver(rng: np.random.Generator, desired_speed_mps: float, **overrides: float) -> DriverParams:
    """An ordinary, attentive driver with a little spread in temperament."""
    params = dict(
        desired_speed_mps=desired_speed_mps,
        max_accel_mps2=rng.uniform(1.0, 2.0),
        comfort_decel_mps2=rng.uniform(1.5, 2.5),
        time_headway_s=rng.uniform(1.2, 2.0),
        min_gap_m=rng.uniform(2.0, 3.0),
    )
    return DriverParams(**{**params, **overrides})


def _stream(
    rng: np.random.Generator,
    ids: Iterator[int],
    path: Path,
    s_from_m: float,
    s_to_m: float,
    gap_m: tuple[float, float],
    speed_range_mps: tuple[float, float],
) -> list[AgentSpec]:
    """Cars at random spacing along ``path`` between two arc lengths, cruising at random speeds."""
    agents = []
    s = s_from_m + rng.uniform(0.0, gap_m[1])
    while s < s_to_m:
        speed = rng.uniform(*speed_range_mps)
        agents.append(
            AgentSpec(
                track_id=next(ids),
                path=path,
                s0_m=s,
                speed0_mps=speed,
                driver=_driver(rng, speed),
                length_m=rng.uniform(4.2, 5.0),
                width_m=rng.uniform(1.8, 2.0),
            )
        )
        s += rng.uniform(*gap_m)
    return agents


def _oncoming(rng: np.random.Generator, ids: Iterator[int]) -> list[AgentSpec]:
    """Westbound traffic on both lanes (never in the ego's way; it fills the scene like real traffic)."""
    limit = MAIN_ROAD_SPEED_LIMIT_MPS
    return [
        agent
        for column in ("W1", "W2")
        for agent in _stream(rng, ids, town().column_path(column), 150.0, 600.0, (35.0, 80.0), (0.75 * limit, limit))
    ]


def _base(
    name: str,
    seed: int,
    rng: np.random.Generator,
    column: str,
    s0_m: float,
    speed0_mps: float,
    agents: list[AgentSpec],
    duration_s: float = 15.0,
) -> Scenario:
    return Scenario(
        name=name,
        seed=seed,
        duration_s=duration_s,
        route=column_lanes(column),
        ego_path=town().column_path(column),
        ego_s0_m=s0_m,
        ego_speed0_mps=speed0_mps,
        agents=tuple(agents),
        environment=_environment(rng),
    )


def plain(seed: int) -> Scenario:
    """Ordinary traffic: slower cars ahead in the ego's lane, faster ones in the next lane, an attentive
    follower, oncoming traffic; through the intersection and into the curve."""
    rng, ids = np.random.default_rng(seed), count(1)
    limit, s0 = MAIN_ROAD_SPEED_LIMIT_MPS, 150.0
    speed0 = rng.uniform(0.8, 0.95) * limit
    e2, e1 = town().column_path("E2"), town().column_path("E1")
    agents = [
        *_stream(rng, ids, e2, s0 + 30.0, s0 + 200.0, (40.0, 90.0), (0.6 * limit, 0.85 * limit)),
        *_stream(rng, ids, e1, s0 - 60.0, s0 + 200.0, (30.0, 70.0), (0.85 * limit, 1.05 * limit)),
        AgentSpec(
            track_id=next(ids),
            path=e2,
            s0_m=s0 - rng.uniform(25.0, 40.0),
            speed0_mps=speed0,
            driver=_driver(rng, limit),
        ),
        *_oncoming(rng, ids),
    ]
    return _base("plain", seed, rng, "E2", s0, speed0, agents, duration_s=20.0)


def lead_brake(seed: int) -> Scenario:
    """The car ahead brakes hard to a stop (something ran onto the road), waits, drives on -> front."""
    rng, ids = np.random.default_rng(seed), count(1)
    limit, s0 = MAIN_ROAD_SPEED_LIMIT_MPS, 150.0
    speed0 = rng.uniform(0.8, 1.0) * limit
    gap = speed0 * rng.uniform(1.0, 1.6)  # bumper to bumper, seconds of headway
    lead = AgentSpec(
        track_id=next(ids),
        path=town().column_path("E2"),
        s0_m=s0 + EGO_LENGTH_M + gap,
        speed0_mps=speed0,
        driver=_driver(rng, speed0),
        hard_brake=HardBrake(
            at_s=rng.uniform(3.0, 6.0), decel_mps2=rng.uniform(6.0, 8.0), hold_s=rng.uniform(2.0, 4.0)
        ),
    )
    return _base("lead_brake", seed, rng, "E2", s0, speed0, [lead, *_oncoming(rng, ids)])


def cut_in(seed: int) -> Scenario:
    """A faster car in the next lane pulls into the ego's lane right beside it, without looking -> side."""
    rng, ids = np.random.default_rng(seed), count(1)
    limit, s0 = MAIN_ROAD_SPEED_LIMIT_MPS, 150.0
    speed0 = rng.uniform(0.8, 0.95) * limit
    closing = rng.uniform(0.5, 1.5)
    trigger_ahead, trigger_time = rng.uniform(-0.5, 1.5), rng.uniform(2.5, 5.0)
    cutter = AgentSpec(
        track_id=next(ids),
        path=town().column_path("E1"),
        s0_m=s0 + trigger_ahead - closing * trigger_time,
        speed0_mps=speed0 + closing,
        driver=_driver(rng, speed0 + closing),
        lane_change=LaneChange(offset_m=-LANE_WIDTH_M, duration_s=rng.uniform(2.5, 3.5), trigger_ahead_m=trigger_ahead),
    )
    return _base("cut_in", seed, rng, "E2", s0, speed0, [cutter, *_oncoming(rng, ids)])


def crossing(seed: int) -> Scenario:
    """A car on the side road runs its stop line and drives into the side of the ego at the junction -> side.

    It is placed so that its front reaches the ego's right side as the ego's centre reaches its path,
    if the ego kept its initial speed (a T-bone); it looks at nothing.
    """
    rng, ids = np.random.default_rng(seed), count(1)
    limit, s0 = MAIN_ROAD_SPEED_LIMIT_MPS, 200.0
    speed0 = limit
    ego_path, runner_path = town().column_path("E2"), town().column_path("N")
    runner_speed, runner_length = rng.uniform(0.8, 1.1) * SIDE_ROAD_SPEED_LIMIT_MPS, rng.uniform(4.2, 5.0)
    runner_x, ego_lane_y = runner_path.points[0, 0], MAIN_COLUMNS["E2"]
    (conflict_ego_s,), _ = project(ego_path, np.array([[runner_x, ego_lane_y]]))
    (ego_side_runner_s,), _ = project(runner_path, np.array([[runner_x, ego_lane_y - 0.5 * EGO_WIDTH_M]]))
    meet_s = (conflict_ego_s - s0) / speed0 + rng.uniform(-0.08, 0.08)
    runner = AgentSpec(
        track_id=next(ids),
        path=runner_path,
        s0_m=ego_side_runner_s - 0.5 * runner_length - runner_speed * meet_s,
        speed0_mps=runner_speed,
        driver=_driver(rng, runner_speed, attention_ttc_s=0.0),
        length_m=runner_length,
    )
    return _base("crossing", seed, rng, "E2", s0, speed0, [runner, *_oncoming(rng, ids)])


def fast_follower(seed: int) -> Scenario:
    """The ego pulls away slowly; a speeding driver behind, eyes on the phone, looks up late -> rear.

    The follower notices the ego only when its time to collision falls to 1.2-1.6 s, and brakes (at
    up to 6 m/s^2) after a reaction time that leaves 0.55-0.7 s of it: braking from a closing speed
    c takes c / 12 s, so the 8.7-12.8 m/s at which it closes on an ego that keeps its initial
    6-8 m/s end in a collision, and the at most 4.9 m/s on an ego at the speed limit do not.
    """
    rng, ids = np.random.default_rng(seed), count(1)
    limit, s0 = MAIN_ROAD_SPEED_LIMIT_MPS, 150.0
    speed0 = rng.uniform(6.0, 8.0)
    follower_speed = rng.uniform(1.2, 1.35) * limit
    attention = rng.uniform(1.2, 1.6)
    arrival_s = rng.uniform(6.0, 9.0)  # when it would reach an ego that kept its initial speed
    follower = AgentSpec(
        track_id=next(ids),
        path=town().column_path("E2"),
        s0_m=s0 - EGO_LENGTH_M - (follower_speed - speed0) * arrival_s,
        speed0_mps=follower_speed,
        driver=_driver(
            rng,
            follower_speed,
            attention_ttc_s=attention,
            reaction_time_s=attention - rng.uniform(0.55, 0.7),
            max_decel_mps2=6.0,
        ),
    )
    e1 = town().column_path("E1")
    agents = [
        follower,
        *_stream(rng, ids, e1, s0 - 80.0, s0 + 150.0, (40.0, 80.0), (0.9 * limit, limit)),
        *_oncoming(rng, ids),
    ]
    return _base("fast_follower", seed, rng, "E2", s0, speed0, agents)


SCENARIOS: dict[str, Callable[[int], Scenario]] = {
    "plain": plain,
    "lead_brake": lead_brake,
    "cut_in": cut_in,
    "crossing": crossing,
    "fast_follower": fast_follower,
}


def make_scenario(name: str, seed: int) -> Scenario:
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
    return factory(seed)


def episode_spec(scenario: str, seed: int, episode_id: int) -> tuple[str, int]:
    """(scenario, seed) of episode ``episode_id`` of a run, from the id alone: ``all`` cycles through the suite;
    episode i uses seed + i."""
    if scenario != "all" and scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)} (or all)")
    names = list(SCENARIOS) if scenario == "all" else [scenario]
    return names[episode_id % len(names)], seed + episode_id


def suite_schedule(scenario: str, episodes: int, seed: int) -> list[tuple[str, int]]:
    """(scenario, seed) of episodes 0 .. episodes - 1."""
    return [episode_spec(scenario, seed, i) for i in range(episodes)]
