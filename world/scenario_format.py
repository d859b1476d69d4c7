"""The scenario file format (YAML or JSON): one pydantic model tree, its JSON Schema committed as
``unity_protocol/schema/scenario.schema.json`` (``bcssn-sim scenario schema --out``), a check that the committed
copy is what the models generate (tests/test_scenario_files.py), and the safe expressions its numbers may be.

A number in a file is a literal, an expression over named values (``"ego_start_s_m + 30"``) or a distribution
(``{uniform: [a, b]}``, ``{normal: [mean, std]}``, ``{choice: [a, b, ...]}``) whose bounds may be expressions.
Expressions are parsed by an ``ast`` walker that admits numbers, names, ``+ - * /``, unary minus, parentheses and
the functions in ``FUNCTIONS``; nothing is ever handed to ``eval``. Sampling (``world.scenario_sampling``) draws
them from the episode's seed in the order docs/scenarios.md gives.
"""

import ast
import json
import operator
from collections.abc import Callable, Iterator
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StringConstraints,
    TypeAdapter,
    model_validator,
)

FORMAT_VERSION = 1
MAX_EXPRESSION_CHARS = 500  # an expression is a formula, not a program: this bounds its tree's depth too
SCHEMA_PATH = Path(__file__).parent.parent / "unity_protocol" / "schema" / "scenario.schema.json"
# The functions an expression may call; numpy's, so that a file computes what the Python scenarios computed.
FUNCTIONS: dict[str, Callable[..., Any]] = {
    "min": min,
    "max": max,
    "abs": abs,
    "sqrt": np.sqrt,
    "cos": np.cos,
    "sin": np.sin,
}
_BINARY: dict[type[ast.operator], Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
}


class ExpressionError(ValueError):
    """An expression that is not one the format admits."""


@lru_cache(maxsize=4096)
def parse_expression(text: str) -> ast.expr:
    """The expression's tree, checked node by node (cached: every episode evaluates the same few texts)."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError as exc:
        raise ExpressionError(f"not an expression: {text!r} ({exc.msg})") from None
    for node in ast.walk(tree):
        _check_node(node, text)
    return tree


def _check_node(node: ast.AST, text: str) -> None:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(f"{text!r}: only numbers are constants, not {node.value!r}")
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in _BINARY:
            raise ExpressionError(f"{text!r}: operator {type(node.op).__name__} is not one of + - * /")
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            raise ExpressionError(f"{text!r}: unary {type(node.op).__name__} is not - or +")
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS or node.keywords:
            raise ExpressionError(f"{text!r}: a call is one of {', '.join(FUNCTIONS)} with plain arguments")
    elif not isinstance(node, (ast.Name, ast.Load, ast.operator, ast.unaryop)):
        raise ExpressionError(f"{text!r}: {type(node).__name__} is not allowed in an expression")


def expression_names(text: str) -> set[str]:
    """The values an expression reads (function names excluded)."""
    tree = parse_expression(text)
    called = [n.func for n in ast.walk(tree) if isinstance(n, ast.Call)]
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and not any(n is f for f in called)}


def evaluate_expression(text: str, values: dict[str, float]) -> float:
    """The expression's value over ``values``; an unknown name raises KeyError (the caller names the field)."""
    return float(_evaluate(parse_expression(text), values))


def _evaluate(node: ast.expr, values: dict[str, float]) -> Any:
    if isinstance(node, ast.Constant):
        assert isinstance(node.value, (int, float))  # parse_expression admitted numbers only
        return float(node.value)
    if isinstance(node, ast.Name):
        return values[node.id]
    if isinstance(node, ast.BinOp):
        return _BINARY[type(node.op)](_evaluate(node.left, values), _evaluate(node.right, values))
    if isinstance(node, ast.UnaryOp):
        operand = _evaluate(node.operand, values)
        return -operand if isinstance(node.op, ast.USub) else operand
    assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)  # parse_expression admitted nothing else
    arguments = [_evaluate(arg, values) for arg in node.args]
    with np.errstate(invalid="ignore"):  # sqrt(-1) is nan, which the sampler refuses with the field's name
        return FUNCTIONS[node.func.id](*arguments)


def _valid_expression(text: str) -> str:
    parse_expression(text)
    return text


Expression = Annotated[
    str,
    StringConstraints(max_length=MAX_EXPRESSION_CHARS),  # checked before the text is parsed
    AfterValidator(_valid_expression),
    Field(
        description="an expression over named values: numbers, names, + - * /, unary minus, parentheses, "
        f"{', '.join(FUNCTIONS)}"
    ),
]
# Numbers are never coerced from booleans; a string is an expression.
Scalar = StrictFloat | StrictInt | Expression


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Uniform(_Model):
    """One draw of ``rng.uniform(low, high)``."""

    uniform: tuple[Scalar, Scalar] = Field(description="[low, high]")


class Normal(_Model):
    """One draw of ``rng.normal(mean, std)``."""

    normal: tuple[Scalar, Scalar] = Field(description="[mean, std]")


class Choice(_Model):
    """One draw of ``rng.integers(len(choice))``: that item."""

    choice: list[Scalar] = Field(min_length=1)


Distribution = Uniform | Normal | Choice
Number = Scalar | Distribution


def uniform(low: float, high: float) -> Uniform:
    return Uniform(uniform=(low, high))


class Ego(_Model):
    """The ego drives along one column of the town (its three lanes are the route), from ``start_s_m``."""

    column: str = Field(description="the town's lane column: E1, E2 (eastbound), W1, W2 (westbound), N, S")
    start_s_m: Number = Field(description="arc length along the column's path where the ego starts")
    speed_mps: Number = Field(description="initial speed, m/s (every planner starts with it)")


class Driver(_Model):
    """IDM parameters and attention (model.driver_model.DriverParams). A field left out is an ordinary, attentive
    driver: the distributions below (drawn in this order)."""

    desired_speed_mps: Number | None = Field(None, description="default: the vehicle's own initial speed")
    max_accel_mps2: Number = uniform(1.0, 2.0)
    comfort_decel_mps2: Number = uniform(1.5, 2.5)
    time_headway_s: Number = uniform(1.2, 2.0)
    min_gap_m: Number = uniform(2.0, 3.0)
    max_decel_mps2: Number = 8.0
    attention_ttc_s: Number | None = Field(
        None, description="notices the vehicle ahead only below this time to collision (default: always; 0: never)"
    )
    reaction_time_s: Number = 0.0


class HardBrake(_Model):
    """Brake at ``decel_mps2`` from ``at_s`` (sim time) to a stop, stay stopped ``hold_s``, then drive on."""

    at_s: Number
    decel_mps2: Number
    hold_s: Number


class LaneChange(_Model):
    """Move ``offset_m`` sideways (left +) over ``duration_s`` once ``trigger_ahead_m`` ahead of the ego along the
    vehicle's path (centre to centre; negative: behind), looking at nobody."""

    offset_m: Number
    duration_s: Number
    trigger_ahead_m: Number


class MeetEgo(_Model):
    """Start so that the vehicle's front reaches the ego's near side where its column crosses the ego's, when the
    ego's centre gets there at its initial speed, ``time_offset_s`` later (a side-road column crossing a main-road
    one)."""

    time_offset_s: Number = 0.0


class Vehicle(_Model):
    """One car. Its ``variables`` are drawn first and seen only by its own fields."""

    kind: Literal["vehicle"]
    variables: dict[str, Number] = Field(default_factory=dict)
    column: str
    speed_mps: Number
    driver: Driver = Driver()
    length_m: Number = 4.5
    width_m: Number = 1.9
    start_s_m: Number | None = Field(None, description="arc length along its column's path (or meet_ego)")
    meet_ego: MeetEgo | None = None
    hard_brake: HardBrake | None = None
    lane_change: LaneChange | None = None

    @model_validator(mode="after")
    def _one_start(self) -> "Vehicle":
        if (self.start_s_m is None) == (self.meet_ego is None):
            raise ValueError("a vehicle has exactly one of start_s_m and meet_ego")
        return self


class Stream(_Model):
    """Cars along a column between two arc lengths: the first at ``from_s_m`` + uniform(0, gap max), then one every
    uniform(gap min, gap max) metres while before ``to_s_m``; each car draws its speed, driver, length and width."""

    kind: Literal["stream"]
    column: str
    from_s_m: Number
    to_s_m: Number
    gap_m: tuple[Scalar, Scalar] = Field(description="[min, max] metres between consecutive cars' centres")
    speed_mps: Number = Field(description="each car's initial speed (its desired speed unless driver says)")
    driver: Driver = Driver()
    length_m: Number = uniform(4.2, 5.0)
    width_m: Number = uniform(1.8, 2.0)


class Environment(_Model):
    """Wind (speed and the direction it blows towards) and the road's grade, for the dynamic ego model."""

    wind_speed_mps: Number = 0.0
    wind_direction_rad: Number = 0.0
    road_grade_rad: Number = 0.0


Agent = Annotated[Vehicle | Stream, Field(discriminator="kind")]


class ScenarioFile(_Model):
    """One scenario: a family of episodes, episode = pure function of (file, seed)."""

    version: Literal[1] = Field(description="the format's version")
    name: str = Field(
        pattern=r"^[A-Za-z0-9_.-]+$", max_length=64, description="the scenario's name in runs and results"
    )
    description: str = ""
    road_network: Literal["town"] = Field("town", description="the built-in town (world/roads.py)")
    variables: dict[str, Number] = Field(default_factory=dict, description="named values, drawn in file order")
    duration_s: Number
    ego: Ego
    agents: list[Agent] = Field(default_factory=list, description="vehicles and streams, in track-id order")
    environment: Environment = Environment()


class SuiteEntry(_Model):
    """A scenario of a suite: a file (relative to the suite's file) or a known scenario's name."""

    file: Path | None = None
    name: str | None = None
    weight: int = Field(1, ge=1, description="episodes of it in each cycle of the suite")

    @model_validator(mode="after")
    def _one_source(self) -> "SuiteEntry":
        if (self.file is None) == (self.name is None):
            raise ValueError("a suite entry has exactly one of file and name")
        return self


class SuiteFile(_Model):
    version: Literal[1]
    scenarios: list[SuiteEntry] = Field(min_length=1)


# The text fields of the models: names and tags, not expressions.
_TEXT_FIELDS = frozenset({"version", "name", "description", "road_network", "kind", "column"})


def numbers(value: Any, loc: tuple[str | int, ...] = ()) -> Iterator[tuple[tuple[str | int, ...], Any]]:
    """Every Number in a model tree, with its field path."""
    if isinstance(value, (Uniform, Normal, Choice, str)) or type(value) in (int, float):
        yield loc, value
    elif isinstance(value, BaseModel):
        for name in (n for n in type(value).model_fields if n not in _TEXT_FIELDS):
            yield from numbers(getattr(value, name), (*loc, name))
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from numbers(item, (*loc, key))
    elif isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            yield from numbers(item, (*loc, index))


def number_expressions(number: Any) -> list[str]:
    """The expressions in one Number (a distribution's bounds included)."""
    parts = number.uniform if isinstance(number, Uniform) else number.normal if isinstance(number, Normal) else None
    items = parts if parts is not None else number.choice if isinstance(number, Choice) else (number,)
    return [item for item in items if isinstance(item, str)]


def scenario_schema() -> dict:
    schema = TypeAdapter(ScenarioFile).json_schema()
    schema["title"] = f"bcssn-sim scenario file, version {FORMAT_VERSION}"
    schema["$id"] = f"https://bcssn-sim/scenario/{FORMAT_VERSION}"
    return schema


def schema_text() -> str:
    return json.dumps(scenario_schema(), indent=2, sort_keys=True) + "\n"


def write_schema(path: Path = SCHEMA_PATH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(schema_text())
    return path
