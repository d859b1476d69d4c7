"""Sampling a scenario file (``world.scenario_format``) into one episode, a pure function of (file, seed).

Every draw comes from ``np.random.default_rng(seed)`` in one fixed order (docs/scenarios.md): the file's
``variables`` in file order, ``duration_s``, the ego (start, speed), the agents in list order (a vehicle: its
own variables, speed, driver, length, width, start, hard brake, lane change; a stream: its range, the first
car's offset, then per car speed, driver, length, width and the gap to the next), and the environment (wind
speed, wind direction, grade). A field that is a distribution draws once each time it is evaluated, a literal
or an expression never. The arithmetic is the same operations, in the same order, as the Python scenarios that
the built-in files replaced, so their episodes are bit-identical.
"""

import math
from collections.abc import Iterator
from functools import lru_cache
from itertools import count

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from model.driver_model import DriverParams
from model.polyline import Path, project
from unity_protocol.messages import Environment, Observation, VehicleParams
from world.roads import (
    LANE_WIDTH_M,
    MAIN_COLUMNS,
    MAIN_ROAD_SPEED_LIMIT_MPS,
    SIDE_COLUMNS,
    SIDE_ROAD_SPEED_LIMIT_MPS,
    RoadNetwork,
    build_town,
    column_lanes,
)
from world.scenario_format import (
    Choice,
    Driver,
    Normal,
    Number,
    ScenarioFile,
    Stream,
    Uniform,
    Vehicle,
    evaluate_expression,
)
from world.traffic import HardBrake, LaneChange

EGO_LENGTH_M = VehicleParams().length_m
EGO_WIDTH_M = VehicleParams().width_m
TOWN_COLUMNS = (*MAIN_COLUMNS, *SIDE_COLUMNS)
# The names every expression may read; the ego's two after the ego is sampled.
CONSTANTS: dict[str, float] = {
    "main_road_speed_limit_mps": MAIN_ROAD_SPEED_LIMIT_MPS,
    "side_road_speed_limit_mps": SIDE_ROAD_SPEED_LIMIT_MPS,
    "lane_width_m": LANE_WIDTH_M,
    "ego_length_m": EGO_LENGTH_M,
    "ego_width_m": EGO_WIDTH_M,
    "pi": float(np.pi),
}
EGO_NAMES = ("ego_start_s_m", "ego_speed_mps")
# What the world needs of a hard brake (it decelerates, it waits) and of a lane change (it takes time).
_BRAKE: dict[str, dict[str, float]] = {"decel_mps2": {"above": 0.0}, "hold_s": {"low": 0.0}}
_CHANGE: dict[str, dict[str, float]] = {"duration_s": {"above": 0.0}}
# The driver's fields, in draw order, with what the IDM needs of each.
_DRIVER_BOUNDS: dict[str, dict[str, float]] = {
    "desired_speed_mps": {"low": 0.0},
    "max_accel_mps2": {"above": 0.0},
    "comfort_decel_mps2": {"above": 0.0},
    "time_headway_s": {"low": 0.0},
    "min_gap_m": {"low": 0.0},
    "max_decel_mps2": {"above": 0.0},
    "attention_ttc_s": {"low": 0.0},
    "reaction_time_s": {"low": 0.0},
}
# An episode's agents travel in every Observation, which holds at most this many.
MAX_AGENTS: int = next(m.max_length for m in Observation.model_fields["agents"].metadata if hasattr(m, "max_length"))
Loc = tuple[str | int, ...]


class ScenarioError(ValueError):
    """A value a file gives that no episode can have (an empty stream, a non-positive duration, an unknown name),
    at ``loc``, the field's path in the file."""

    def __init__(self, loc: Loc, message: str) -> None:
        super().__init__(f"{format_loc(loc)}: {message}")
        self.loc, self.message = loc, message


def format_loc(loc: Loc) -> str:
    return ".".join(str(part) for part in loc) or "(file)"


@lru_cache(maxsize=1)
def town() -> RoadNetwork:
    return build_town()


@lru_cache(maxsize=len(TOWN_COLUMNS))
def column_path(column: str) -> Path:
    """One path object per column, shared by every episode (traffic dedupes its agents' paths by identity)."""
    return town().column_path(column)


class SampledVehicle(BaseModel):
    model_config = ConfigDict(frozen=True, ser_json_inf_nan="strings")

    track_id: int
    column: str
    s0_m: float
    speed0_mps: float
    driver: DriverParams
    length_m: float
    width_m: float
    hard_brake: HardBrake | None = None
    lane_change: LaneChange | None = None


class SampledEpisode(BaseModel):
    """What a seed gives of a file: every number drawn (``scenario show``); ``world.scenarios`` builds the world's
    Scenario from it."""

    model_config = ConfigDict(frozen=True, ser_json_inf_nan="strings")

    name: str
    seed: int
    road_network: str
    duration_s: float
    ego_column: str
    route: tuple[str, ...]
    ego_s0_m: float
    ego_speed0_mps: float
    agents: tuple[SampledVehicle, ...]
    environment: Environment


def sample(scenario: ScenarioFile, seed: int) -> SampledEpisode:
    return _Sampler(seed).episode(scenario)


class _Sampler:
    def __init__(self, seed: int) -> None:
        self.seed, self.rng = seed, np.random.default_rng(seed)

    def episode(self, scenario: ScenarioFile) -> SampledEpisode:
        scope = self.variables(scenario.variables, dict(CONSTANTS), ("variables",))
        duration_s = self.number(scenario.duration_s, scope, ("duration_s",), above=0.0)
        ego = scenario.ego
        _check_column(ego.column, ("ego", "column"))
        start_s_m = self.number(ego.start_s_m, scope, ("ego", "start_s_m"))
        speed_mps = self.number(ego.speed_mps, scope, ("ego", "speed_mps"), low=0.0)
        scope = {**scope, EGO_NAMES[0]: start_s_m, EGO_NAMES[1]: speed_mps}
        ids = count(1)
        agents: list[SampledVehicle] = [
            vehicle
            for index, agent in enumerate(scenario.agents)
            for vehicle in (
                [self.vehicle(agent, scope, ("agents", index), next(ids), ego.column)]
                if isinstance(agent, Vehicle)
                else self.stream(agent, scope, ("agents", index), ids)
            )
        ]
        if len(agents) > MAX_AGENTS:
            raise ScenarioError(("agents",), f"{len(agents)} agents, more than the {MAX_AGENTS} an observation holds")
        return SampledEpisode(
            name=scenario.name,
            seed=self.seed,
            road_network=scenario.road_network,
            duration_s=duration_s,
            ego_column=ego.column,
            route=column_lanes(ego.column),
            ego_s0_m=start_s_m,
            ego_speed0_mps=speed_mps,
            agents=tuple(agents),
            environment=self.environment(scenario, scope),
        )

    def variables(self, variables: dict[str, Number], scope: dict[str, float], loc: Loc) -> dict[str, float]:
        """``scope`` and the variables, each drawn in file order and seen by those after it."""
        scope = dict(scope)
        for name, value in variables.items():
            scope[name] = self.number(value, scope, (*loc, name))
        return scope

    def vehicle(
        self, agent: Vehicle, scope: dict[str, float], loc: Loc, track_id: int, ego_column: str
    ) -> SampledVehicle:
        _check_column(agent.column, (*loc, "column"))
        scope = self.variables(agent.variables, scope, (*loc, "variables"))
        speed = self.number(agent.speed_mps, scope, (*loc, "speed_mps"), low=0.0)
        driver = self.driver(agent.driver, speed, scope, (*loc, "driver"))
        length = self.number(agent.length_m, scope, (*loc, "length_m"), above=0.0)
        width = self.number(agent.width_m, scope, (*loc, "width_m"), above=0.0)
        if agent.start_s_m is not None:
            s0 = self.number(agent.start_s_m, scope, (*loc, "start_s_m"))
        else:
            assert agent.meet_ego is not None  # the model has one of the two
            offset_s = self.number(agent.meet_ego.time_offset_s, scope, (*loc, "meet_ego", "time_offset_s"))
            s0 = _meet_ego_start(agent.column, ego_column, scope, speed, length, offset_s, (*loc, "meet_ego"))
        brake, change = agent.hard_brake, agent.lane_change
        return SampledVehicle(
            track_id=track_id,
            column=agent.column,
            s0_m=s0,
            speed0_mps=speed,
            driver=driver,
            length_m=length,
            width_m=width,
            hard_brake=None if brake is None else HardBrake(*self.fields(brake, scope, (*loc, "hard_brake"), **_BRAKE)),
            lane_change=None
            if change is None
            else LaneChange(*self.fields(change, scope, (*loc, "lane_change"), **_CHANGE)),
        )

    def stream(self, stream: Stream, scope: dict[str, float], loc: Loc, ids: Iterator[int]) -> list[SampledVehicle]:
        _check_column(stream.column, (*loc, "column"))
        s_from = self.number(stream.from_s_m, scope, (*loc, "from_s_m"))
        s_to = self.number(stream.to_s_m, scope, (*loc, "to_s_m"))
        gap_min, gap_max = (self.number(v, scope, (*loc, "gap_m", k)) for k, v in enumerate(stream.gap_m))
        if not s_from < s_to:
            raise ScenarioError((*loc, "to_s_m"), f"the stream's range is empty: from {s_from:g} m to {s_to:g} m")
        if not 0.0 < gap_min <= gap_max:
            raise ScenarioError((*loc, "gap_m"), f"need 0 < min <= max, got [{gap_min:g}, {gap_max:g}] m")
        cars: list[SampledVehicle] = []
        s = s_from + self.rng.uniform(0.0, gap_max)
        while s < s_to:
            if len(cars) == MAX_AGENTS:  # before a huge range with a tiny gap fills the memory
                raise ScenarioError(loc, f"the stream has more than the {MAX_AGENTS} agents an observation holds")
            speed = self.number(stream.speed_mps, scope, (*loc, "speed_mps"), low=0.0)
            cars.append(
                SampledVehicle(
                    track_id=next(ids),
                    column=stream.column,
                    s0_m=s,
                    speed0_mps=speed,
                    driver=self.driver(stream.driver, speed, scope, (*loc, "driver")),
                    length_m=self.number(stream.length_m, scope, (*loc, "length_m"), above=0.0),
                    width_m=self.number(stream.width_m, scope, (*loc, "width_m"), above=0.0),
                )
            )
            s += self.rng.uniform(gap_min, gap_max)
        return cars

    def driver(self, driver: Driver, speed_mps: float, scope: dict[str, float], loc: Loc) -> DriverParams:
        """The IDM's parameters in ``Driver``'s field order; the IDM divides by the accelerations (> 0) and needs
        no negative speed, headway, gap or reaction time."""
        values = {"desired_speed_mps": speed_mps}
        for name, bound in _DRIVER_BOUNDS.items():
            value = getattr(driver, name)
            if value is not None:
                values[name] = self.number(value, scope, (*loc, name), **bound)
        return DriverParams(**values)

    def fields(self, model: BaseModel, scope: dict[str, float], loc: Loc, **bounds: dict[str, float]) -> list[float]:
        """A model's numbers in its fields' order, each within its ``bounds`` (``low``/``above``) if given."""
        return [
            self.number(getattr(model, name), scope, (*loc, name), **bounds.get(name, {}))
            for name in type(model).model_fields
        ]

    def environment(self, scenario: ScenarioFile, scope: dict[str, float]) -> Environment:
        wind_speed, wind_dir, grade = self.fields(scenario.environment, scope, ("environment",))
        try:
            return Environment(
                wind_x_mps=wind_speed * np.cos(wind_dir),
                wind_y_mps=wind_speed * np.sin(wind_dir),
                road_grade_rad=grade,
            )
        except ValidationError as exc:  # the wire's bounds (a grade within +-0.5 rad, a wind of road speeds)
            error = exc.errors()[0]
            raise ScenarioError(("environment",), f"{error['loc'][0]}: {error['msg']}") from None

    def number(
        self, value: Number, scope: dict[str, float], loc: Loc, low: float | None = None, above: float | None = None
    ) -> float:
        """One Number's value, finite, at least ``low`` or more than ``above`` if given; a distribution draws
        once."""
        number = self._draw(value, scope, loc)
        if not math.isfinite(number):
            raise ScenarioError(loc, f"is {number} (a number must be finite)")
        if low is not None and number < low:
            raise ScenarioError(loc, f"must be at least {low:g}, got {number:g}")
        if above is not None and not number > above:
            raise ScenarioError(loc, f"must be positive, got {number:g}")
        return number

    def _draw(self, value: Number, scope: dict[str, float], loc: Loc) -> float:
        if isinstance(value, Uniform):
            low, high = (_scalar(v, scope, loc) for v in value.uniform)
            return float(self.rng.uniform(low, high))
        if isinstance(value, Normal):
            mean, std = (_scalar(v, scope, loc) for v in value.normal)
            if std < 0.0:
                raise ScenarioError(loc, f"a normal's std must not be negative, got {std:g}")
            return float(self.rng.normal(mean, std))
        if isinstance(value, Choice):
            return _scalar(value.choice[int(self.rng.integers(len(value.choice)))], scope, loc)
        return _scalar(value, scope, loc)


def _scalar(value: float | int | str, scope: dict[str, float], loc: Loc) -> float:
    try:
        return evaluate_expression(value, scope) if isinstance(value, str) else float(value)
    except KeyError as exc:
        raise ScenarioError(loc, f"{value!r} names {exc.args[0]!r}, which is not defined before it") from None
    except (ZeroDivisionError, TypeError, OverflowError) as exc:
        raise ScenarioError(loc, f"{value!r}: {exc}") from None


def _check_column(column: str, loc: Loc) -> None:
    if column not in TOWN_COLUMNS:
        raise ScenarioError(loc, f"unknown column {column!r}; the town's columns are {', '.join(TOWN_COLUMNS)}")


def _meet_ego_start(
    column: str, ego_column: str, scope: dict[str, float], speed_mps: float, length_m: float, offset_s: float, loc: Loc
) -> float:
    """Where a side-road vehicle starts so that its front reaches the ego's near side at the crossing of the two
    columns (the side column's x, the main column's y) as the ego's centre gets there at its initial speed, plus
    ``offset_s``: the vehicle is as far from that point as it drives in that time."""
    if column not in SIDE_COLUMNS or ego_column not in MAIN_COLUMNS:
        raise ScenarioError(
            loc,
            f"meet_ego needs a side-road column ({', '.join(SIDE_COLUMNS)}) crossing the ego's "
            f"main-road column ({', '.join(MAIN_COLUMNS)}), got {column} and {ego_column}",
        )
    ego_s0, ego_speed = scope[EGO_NAMES[0]], scope[EGO_NAMES[1]]
    if not ego_speed > 0.0:
        raise ScenarioError(loc, "meet_ego needs an ego that moves (its speed_mps is not positive)")
    path = column_path(column)
    x, ego_lane_y = path.points[0, 0], MAIN_COLUMNS[ego_column]
    towards = np.sign(path.points[-1, 1] - path.points[0, 1])  # +1: it comes from the south, meets the ego's right
    (conflict_ego_s,), _ = project(column_path(ego_column), np.array([[x, ego_lane_y]]))
    (near_side_s,), _ = project(path, np.array([[x, ego_lane_y - towards * 0.5 * EGO_WIDTH_M]]))
    meet_s = (conflict_ego_s - ego_s0) / ego_speed + offset_s
    return float(near_side_s - 0.5 * length_m - speed_mps * meet_s)
