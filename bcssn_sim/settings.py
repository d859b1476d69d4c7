"""The one configuration surface: every setting of the server, the planner runtime, training and evaluation is
a field of a pydantic model, read from ``BCSSN_*`` environment variables here and nowhere else, and given on
the command line by flags generated from the same fields.

A ``Section`` names a model, the prefix its variables and flags share, and the few flags kept under an older
name. For field ``f`` of a section with prefixes ``P`` (variables) and ``p`` (flags) the variable is
``BCSSN_`` + ``P`` + ``F`` (upper case) and the flag is ``--`` + ``p`` + ``f`` with dashes; a boolean whose
default is true is switched off by ``--no-...``. Precedence, lowest first: the field's default, a base the
command gives (e.g. eval's defaults, a settings file), the environment, the flags given. Library code takes the
resulting models as arguments and reads no environment: a process's settings are visible in one place, and a
parent hands a child its settings explicitly (``serve --settings FILE``).

Complex values (lists, tuples, dicts) are JSON in a variable (``BCSSN_LISTEN='["tcp/127.0.0.1:7447"]'``) and
repeated flags on the command line (``--listen A --listen B``).
"""

import argparse
import dataclasses
import json
import os
import types
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin

from pydantic import BaseModel, Field, TypeAdapter, ValidationError
from pydantic.fields import FieldInfo

from bcssn_sim.run.config import RunConfig
from model.files import DEFAULT_CACHE_DIR
from model.planners.runtime import PlannerRuntime
from model.training.config import TrainConfig
from server.settings import ServerSettings

ENV_PREFIX = "BCSSN_"
M = TypeVar("M", bound=BaseModel)


class SettingsError(ValueError):
    """A setting out of its range or of the wrong type: which variable or flag, and why, in one line."""


@dataclass(frozen=True)
class Section:
    """One model's fields as variables and flags (see the module's docstring for the names)."""

    model: type[BaseModel]
    env_prefix: str = ""
    flag_prefix: str = ""
    flags: Mapping[str, str] = field(default_factory=dict)  # field -> flag (no dashes) where the name is older
    exclude: frozenset[str] = frozenset()  # fields this section does not expose (the command sets them)
    only: frozenset[str] | None = None  # expose only these fields (a command that uses a part of a model)
    exclusive: tuple[tuple[str, ...], ...] = ()  # groups of fields of which at most one flag may be given

    def fields(self) -> dict[str, FieldInfo]:
        return {
            name: info
            for name, info in self.model.model_fields.items()
            if name not in self.exclude and (self.only is None or name in self.only)
        }

    def env_name(self, name: str) -> str:
        return f"{ENV_PREFIX}{self.env_prefix}{name}".upper()

    def flag(self, name: str) -> str:
        """The field's option string: ``--no-...`` for a boolean that is on by default."""
        info = self.model.model_fields[name]
        negated = _plain(info.annotation) is bool and info.default is True
        return ("--no-" if negated else "--") + self.flag_prefix + self.flags.get(name, name).replace("_", "-")

    def dest(self, name: str) -> str:
        """Where a flag's value lands in the parsed namespace (one name per section and field)."""
        return f"{self.model.__name__}.{name}"


def add_arguments(parser: argparse.ArgumentParser, section: Section) -> None:
    """One flag per field of ``section``, help from the field's description, default and variable; a flag left
    out is absent from the namespace (so the environment or the default decides)."""
    groups = {name: parser.add_mutually_exclusive_group() for names in section.exclusive for name in names[:1]}
    group_of = {name: groups[names[0]] for names in section.exclusive for name in names}
    for name, info in section.fields().items():
        target: Any = group_of.get(name, parser)
        target.add_argument(section.flag(name), **_argument(section, name, info))


def from_arguments(
    section: Section, args: argparse.Namespace, base: Mapping[str, Any] | None = None, environ: Mapping[str, str] = {}
) -> Any:
    """The section's model from ``base`` < the variables in ``environ`` < the flags in ``args``."""
    values = {**(base or {}), **environment_values(section, environ)}
    values.update(
        {name: getattr(args, section.dest(name)) for name in section.fields() if hasattr(args, section.dest(name))}
    )
    return build(section, values)


def environment_values(section: Section, environ: Mapping[str, str]) -> dict[str, Any]:
    """The section's fields set in ``environ``, as raw values (JSON for complex fields) for the model to check."""
    values: dict[str, Any] = {}
    for name, info in section.fields().items():
        text = environ.get(section.env_name(name))
        if text is None:
            continue
        if _is_complex(info.annotation):
            try:
                values[name] = json.loads(text)
            except json.JSONDecodeError:
                raise SettingsError(f"{section.env_name(name)}: not JSON: {text[:60]!r}") from None
        else:
            values[name] = text
    return values


def build(section: Section, values: Mapping[str, Any]) -> Any:
    """``section.model(**values)``, a validation error as one line naming each flag (and its variable)."""
    try:
        return section.model(**values)
    except ValidationError as exc:
        raise SettingsError("; ".join(_describe(section, error) for error in exc.errors())) from None


def process_environment() -> Mapping[str, str]:
    """This process's environment: the one read of it for settings (commands pass it to ``from_arguments``)."""
    return os.environ


def environment_table(sections: Iterable[Section]) -> list[tuple[str, str, str]]:
    """(variable, flag, description) of every setting, for the docs and ``--help``."""
    return [
        (section.env_name(name), section.flag(name), info.description or "")
        for section in sections
        for name, info in section.fields().items()
    ]


def _describe(section: Section, error: Any) -> str:
    loc = error.get("loc") or ()
    name = str(loc[0]) if loc else ""
    message = str(error["msg"]).removeprefix("Value error, ")
    if name not in section.model.model_fields:  # the model's own check of several fields: it names them
        return message
    return f"{section.flag(name)} ({section.env_name(name)}): {message}"


def _argument(section: Section, name: str, info: FieldInfo) -> dict[str, Any]:
    """argparse's keywords for one field: the value checked against the field's own type and constraints at
    parse time, so that a bad value is a usage error (exit 2) naming the flag."""
    kind = _plain(info.annotation)
    default = None if info.is_required() else info.get_default(call_default_factory=True)
    variable = section.env_name(name)
    about = info.description or name.replace("_", " ")
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    common: dict[str, Any] = {"dest": section.dest(name), "default": argparse.SUPPRESS}
    if kind is bool:
        if _is_optional(info.annotation):  # tri-state: None leaves the choice to the program
            return {**common, "action": argparse.BooleanOptionalAction, "help": _help(about, None, variable)}
        if default is True:
            return {**common, "action": "store_false", "help": _help(f"turn off: {about}", None, variable)}
        return {**common, "action": "store_true", "help": _help(about, None, variable)}
    common.update(help=_help(about, default, variable), metavar=extra.get("metavar", name.upper()))
    if get_origin(kind) is list:
        (item,) = get_args(kind)
        return {**common, "action": "append", "type": _checker(item, name)}
    if get_origin(kind) is tuple:
        items = get_args(kind)
        names = common["metavar"]  # one name per item: the field's own list, or its name repeated
        metavar = tuple(names) if isinstance(names, list) else (names,) * len(items)
        return {**common, "nargs": len(items), "type": _checker(items[0], name), "metavar": metavar}
    if get_origin(kind) is Literal:
        return {**common, "choices": [str(c) for c in get_args(kind)], "metavar": None}
    parts = (_without_none(info.annotation), *info.metadata)  # a flag's value is never None
    return {**common, "type": _checker(Annotated[parts] if info.metadata else parts[0], name)}


def _help(about: str, default: Any, variable: str) -> str:
    shown = "" if default is None or default == [] else f"default {_show(default)}; "
    return f"{about} ({shown}env {variable})".replace("%", "%%")


def _checker(annotation: Any, name: str) -> Any:
    adapter: TypeAdapter[Any] = TypeAdapter(annotation)

    def check(text: str) -> Any:
        try:
            return adapter.validate_python(text)
        except ValidationError as exc:
            message = exc.errors()[0]["msg"].removeprefix("Value error, ")
            shown = message if repr(text[:60]) in message else f"{text[:60]!r}: {message}"
            raise argparse.ArgumentTypeError(shown) from None

    check.__name__ = name  # argparse names the type in its own messages
    return check


def _plain(annotation: Any) -> Any:
    """``annotation`` without ``| None``."""
    annotation = _without_none(annotation)
    if get_origin(annotation) is Annotated:
        return _plain(get_args(annotation)[0])
    return annotation


def _without_none(annotation: Any) -> Any:
    """``annotation`` without ``| None``, its own constraints (``Annotated``) kept."""
    if get_origin(annotation) in (Union, types.UnionType):
        rest = [a for a in get_args(annotation) if a is not type(None)]
        if len(rest) == 1:
            return rest[0]
    return annotation


def _is_optional(annotation: Any) -> bool:
    return get_origin(annotation) in (Union, types.UnionType) and type(None) in get_args(annotation)


def _is_complex(annotation: Any) -> bool:
    return get_origin(_plain(annotation)) in (list, tuple, dict)


def _show(value: Any) -> str:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value))
    return str(value)


class CacheSettings(BaseModel):
    """Where bcssn-sim keeps what it builds once and reuses (ONNX exports of checkpoints, the C# client's build,
    the zenoh-c library it loads): one root, ``BCSSN_CACHE_DIR``."""

    cache_dir: Path = Field(DEFAULT_CACHE_DIR, description="cache root (ONNX exports, C# builds)")


CACHE = Section(CacheSettings)


# The sections of the commands. Older flag names are kept where users have them in scripts and the Makefile.
SERVER = Section(ServerSettings, flags={"idle_timeout_s": "idle-timeout", "recording": "record"})
# What a run (demo, eval) lets its user set of its server: the rest (endpoints, id) the run decides.
RUN_SERVER = Section(
    ServerSettings,
    flags=SERVER.flags,
    only=frozenset(
        {"planner", "checkpoint", "safety", "recording", "record", "viewer", "planner_budget_ms", "record_wire"}
    ),
)
# What a command that only builds a planner (lane-keeping) takes of the server's settings.
PLANNER_CHOICE = dataclasses.replace(RUN_SERVER, only=frozenset({"planner", "checkpoint", "safety"}))
PLANNER_RUNTIME = Section(
    PlannerRuntime, env_prefix="planner_", flag_prefix="planner-", exclude=frozenset({"cache_dir"})
)
RUN = Section(
    RunConfig,
    env_prefix="run_",
    flags={"json_path": "json"},
    exclude=frozenset({"server", "runtime"}),
    exclusive=(("episodes", "miles"),),
)
DEMO = dataclasses.replace(RUN, exclude=RUN.exclude | {"replay", "scenes", "from_log"})
TRAINING = Section(
    TrainConfig,
    env_prefix="train_",
    flags={"network": "model", "out_dir": "out"},
    exclude=frozenset({"network_overrides"}),
)
SECTIONS = (SERVER, PLANNER_RUNTIME, CACHE, RUN, TRAINING)


def planner_runtime(args: argparse.Namespace, environ: Mapping[str, str]) -> PlannerRuntime:
    """The planner runtime of a command with PLANNER_RUNTIME's and CACHE's flags: its exports under the cache."""
    cache: CacheSettings = from_arguments(CACHE, args, environ=environ)
    return from_arguments(PLANNER_RUNTIME, args, {"cache_dir": cache.cache_dir}, environ)


def run_config(
    section: Section, args: argparse.Namespace, environ: Mapping[str, str], base: Mapping[str, Any]
) -> RunConfig:
    """A run's config from its flags (``section``: RUN or DEMO), its server's and its planner runtime's."""
    server = from_arguments(RUN_SERVER, args, environ=environ)
    runtime = planner_runtime(args, environ)
    return from_arguments(section, args, {**base, "server": server, "runtime": runtime}, environ)
