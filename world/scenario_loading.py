"""Reading and checking scenario and suite files, and the scenarios installed packages ship.

``load_scenario(path)`` gives a ``ScenarioFile`` or raises ``ScenarioFileError`` listing every problem with the
file, the field's path and (YAML or JSON) its line: the schema's (types, unknown fields), then the semantic ones
(a name an expression reads before it is defined), then what sampling a few seeds finds (an unknown column, a
non-positive duration, a stream with an empty range).

Installed scenarios: a distribution declares entry points in the group ``bcssn_sim.scenarios``; each names an
object that is a directory path, or a function returning an iterable of paths (files or directories). Every
``*.yaml``, ``*.yml`` and ``*.json`` file in a directory is a scenario.
"""

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from world.scenario_format import (
    ScenarioFile,
    SuiteFile,
    Vehicle,
    expression_names,
    number_expressions,
    numbers,
)
from world.scenario_sampling import CONSTANTS, EGO_NAMES, Loc, ScenarioError, format_loc, sample

ENTRY_POINT_GROUP = "bcssn_sim.scenarios"
SCENARIO_SUFFIXES = (".yaml", ".yml", ".json")
M = TypeVar("M", bound=BaseModel)
# libyaml's loader where PyYAML was built with it (ten times the pure-Python one's speed), the same documents.
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
CHECKED_SEEDS = 8  # validation samples seeds 0 .. 7: what a file's numbers can draw into, within reason


@dataclass(frozen=True)
class Problem:
    loc: Loc
    message: str
    line: int | None = None  # 1-based

    def describe(self, path: Path) -> str:
        where = f"{path}:{self.line}" if self.line is not None else str(path)
        return f"{where}: {format_loc(self.loc)}: {self.message}"


class ScenarioFileError(ValueError):
    """A scenario or suite file that cannot be used: every problem found, one line each."""

    def __init__(self, path: Path, problems: list[Problem]) -> None:
        super().__init__("\n".join(problem.describe(path) for problem in problems))
        self.path, self.problems = path, problems


def load_scenario(path: Path) -> ScenarioFile:
    scenario = _load_model(path, ScenarioFile)
    problems = check_scenario(scenario)
    if problems:
        node = _node_tree(path)
        raise ScenarioFileError(path, [Problem(loc, message, _line(node, loc)) for loc, message in problems])
    return scenario


def load_suite(path: Path) -> SuiteFile:
    return _load_model(path, SuiteFile)


def is_suite_file(path: Path) -> bool:
    """Whether a file reads as a suite (a mapping with ``scenarios``) rather than a scenario."""
    data = _read(path)
    return isinstance(data, dict) and "scenarios" in data and "name" not in data


def check_scenario(scenario: ScenarioFile) -> list[tuple[Loc, str]]:
    """The semantic problems: names read before they are defined, then the first error sampling finds."""
    problems = undefined_names(scenario)
    if problems:
        return problems
    for seed in range(CHECKED_SEEDS):
        try:
            sample(scenario, seed)
        except ScenarioError as exc:
            return [(exc.loc, f"{exc.message} (seed {seed})")]
    return []


def undefined_names(scenario: ScenarioFile) -> list[tuple[Loc, str]]:
    """Every expression's names against what is defined where it is evaluated (the sampling order)."""
    problems: list[tuple[Loc, str]] = []

    def check(value: Any, loc: Loc, scope: set[str]) -> None:
        for where, number in numbers(value, loc):
            for text in number_expressions(number):
                for name in sorted(expression_names(text) - scope):
                    problems.append((where, f"{text!r} names {name!r}, which is not defined before it"))

    def define(variables: dict[str, Any], loc: Loc, scope: set[str]) -> set[str]:
        scope = set(scope)
        for name, value in variables.items():
            check(value, (*loc, name), scope)
            scope.add(name)
        return scope

    scope = define(scenario.variables, ("variables",), set(CONSTANTS))
    check(scenario.duration_s, ("duration_s",), scope)
    check(scenario.ego, ("ego",), scope)
    scope |= set(EGO_NAMES)
    for index, agent in enumerate(scenario.agents):
        loc: Loc = ("agents", index)
        local = define(agent.variables, (*loc, "variables"), scope) if isinstance(agent, Vehicle) else scope
        check(agent.model_copy(update={"variables": {}}) if isinstance(agent, Vehicle) else agent, loc, local)
    check(scenario.environment, ("environment",), scope)
    return problems


def _load_model(path: Path, model: type[M]) -> M:
    data = _read(path)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        node = _node_tree(path)
        raise ScenarioFileError(path, _schema_problems(exc, data, node)) from None


def _read(path: Path) -> Any:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioFileError(path, [Problem((), f"cannot read it: {exc.strerror}")]) from None
    try:
        return json.loads(text) if path.suffix == ".json" else yaml.load(text, Loader=_YAML_LOADER)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        line = exc.lineno if isinstance(exc, json.JSONDecodeError) else _yaml_error_line(exc)
        raise ScenarioFileError(
            path, [Problem((), f"not {'JSON' if path.suffix == '.json' else 'YAML'}: {exc}", line)]
        ) from None


def _yaml_error_line(exc: yaml.YAMLError) -> int | None:
    mark = getattr(exc, "problem_mark", None)
    return None if mark is None else mark.line + 1


# The tags pydantic puts in an error's location for the alternatives of a Number, and for the agent kinds.
_NUMBER_BRANCHES = ("float", "int", "Uniform", "Normal", "Choice", "function-after")
_KIND_TAGS = ("vehicle", "stream")
# Errors that only say an alternative did not fit (the field's other alternatives explain nothing more).
_MISFIT = {"float_type", "int_type", "string_type", "model_type", "dict_type", "missing", "extra_forbidden"}
NUMBER_FORMS = (
    "a number, an expression (text) or a distribution ({uniform: [a, b]}, {normal: [mean, std]}, {choice: [...]})"
)


def _schema_problems(exc: ValidationError, data: Any, node: yaml.Node | None) -> list[Problem]:
    """One problem per field. A Number's alternatives (a number, an expression, a distribution) are one field:
    their errors become its one line, the telling one (a bad expression) where there is one."""
    fields: dict[Loc, list[str]] = {}
    for error in exc.errors():
        loc, is_number = _field_loc(tuple(error["loc"]))
        messages = fields.setdefault(loc, [])
        if error["type"] not in _MISFIT or not is_number:
            messages.append(str(error["msg"]).removeprefix("Value error, "))
    problems = []
    for loc, messages in fields.items():
        if messages:
            text = "; ".join(dict.fromkeys(messages))
        else:
            text = f"expected {NUMBER_FORMS}, got {_shown(_value_at(data, loc))}"
        problems.append(Problem(loc, text, _line(node, loc)))
    return problems


def _field_loc(loc: Loc) -> tuple[Loc, bool]:
    """The field's path in the file, without pydantic's union tags; whether the field is a Number."""
    kept: list[str | int] = []
    for part in loc:
        if isinstance(part, str) and part.startswith(_NUMBER_BRANCHES):
            return tuple(kept), True
        if part not in _KIND_TAGS:
            kept.append(part)
    return tuple(kept), False


def _value_at(data: Any, loc: Loc) -> Any:
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _shown(value: Any) -> str:
    text = json.dumps(value, default=str)
    return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def _node_tree(path: Path) -> yaml.Node | None:
    """The file's YAML node tree, for line numbers (JSON is YAML enough for this); None if it does not compose."""
    try:
        return yaml.compose(path.read_text(), Loader=_YAML_LOADER)
    except (OSError, yaml.YAMLError):
        return None


def _line(node: yaml.Node | None, loc: Loc) -> int | None:
    """The line of the deepest node on ``loc``'s path."""
    if node is None:
        return None
    for part in loc:
        child = None
        if isinstance(node, yaml.MappingNode):
            child = next((value for key, value in node.value if key.value == str(part)), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and 0 <= part < len(node.value):
            child = node.value[part]
        if child is None:
            break
        node = child
    return node.start_mark.line + 1


@dataclass(frozen=True)
class Installed:
    """A scenario file an installed distribution ships, or the error of an entry point that gives none."""

    source: str  # "entry point NAME of DISTRIBUTION"
    path: Path | None = None
    error: str | None = None


def installed_scenario_files() -> list[Installed]:
    """The files of every ``bcssn_sim.scenarios`` entry point, in entry point order."""
    found: list[Installed] = []
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        distribution = entry.dist.name if entry.dist is not None else "an unknown distribution"
        source = f"entry point {entry.name} of {distribution}"
        try:
            target = entry.load()
            roots = target() if callable(target) else [target]
            found += [Installed(source, path) for path in _scenario_paths(roots)]
        except Exception as exc:  # a broken plug-in is reported beside the others, not fatal to the listing
            found.append(Installed(source, error=f"{type(exc).__name__}: {exc}"))
    return found


def _scenario_paths(roots: Iterable[Any]) -> Iterator[Path]:
    for root in map(Path, roots):
        if root.is_dir():
            yield from sorted(p for p in root.iterdir() if p.suffix in SCENARIO_SUFFIXES)
        elif root.is_file():
            yield root
        else:
            raise FileNotFoundError(f"{root} is neither a scenario file nor a directory")
