"""``bcssn-sim scenario``: check scenario files, show what a seed draws of one, picture its start, export the
format's JSON Schema (docs/scenarios.md)."""

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bcssn_sim.cli.arguments import non_negative_int, print_or_write_schema

if TYPE_CHECKING:  # world's imports (numpy, the town) wait for the command to run
    from world.scenario_sampling import SampledEpisode

HELP = "validate scenario files, show or render a seed's episode, export the scenario JSON Schema"


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="scenario_command", required=True)
    validate = sub.add_parser(
        "validate", help="check scenario (or suite) files against the schema and the town; exit 2 if any is off"
    )
    validate.add_argument("files", nargs="+", type=Path, metavar="FILE")
    validate.set_defaults(run=_validate)
    show = sub.add_parser("show", help="the episode a seed draws of a scenario, as JSON")
    render = sub.add_parser("render", help="a bird's-eye PNG of the episode's start: lanes, ego, agents")
    for command in (show, render):
        command.add_argument("scenario", metavar="FILE|NAME", help="a scenario file, or a built-in's name")
        command.add_argument("--seed", type=non_negative_int, default=0, metavar="S")
    render.add_argument("--out", type=Path, required=True, metavar="PNG")
    show.set_defaults(run=_show)
    render.set_defaults(run=_render)
    schema = sub.add_parser("schema", help="print the scenario files' JSON Schema, or write it with --out")
    schema.add_argument("--out", type=Path, help="write here (the committed copy is unity_protocol/schema/...)")
    schema.set_defaults(run=_schema)


def _validate(args: argparse.Namespace) -> int:
    from world.scenario_loading import ScenarioFileError, is_suite_file, load_scenario
    from world.scenarios import run_catalogue

    invalid = 0
    for path in args.files:
        try:
            if is_suite_file(path):  # a suite: its entries, and every file it names
                what = "suite of " + ", ".join(run_catalogue((), path).suite)
            else:
                what = load_scenario(path).name
        except ValueError as exc:  # ScenarioFileError, or a suite's unknown name or clash
            print(exc if isinstance(exc, ScenarioFileError) else f"{path}: {exc}", file=sys.stderr)
            invalid += 1
            continue
        print(f"{path}: ok ({what})")
    return 2 if invalid else 0


def _sampled(command: str, text: str, seed: int) -> "SampledEpisode | None":
    """The episode ``seed`` draws of a scenario file, or of a known scenario's name; None (said on stderr, as
    ``bcssn-sim scenario COMMAND: ...``) when the file or the name is not one."""
    from world.scenario_loading import ScenarioFileError, load_scenario
    from world.scenario_sampling import ScenarioError, sample
    from world.scenarios import builtin_catalogue

    path = Path(text)
    try:
        scenario = load_scenario(path) if path.is_file() else builtin_catalogue().entry(text).scenario
        return sample(scenario, seed)
    except (ScenarioFileError, ScenarioError, ValueError) as exc:
        print(f"bcssn-sim scenario {command}: {exc}", file=sys.stderr)
        return None


def _show(args: argparse.Namespace) -> int:
    episode = _sampled("show", args.scenario, args.seed)
    if episode is None:
        return 2
    print(episode.model_dump_json(indent=2))
    return 0


def _render(args: argparse.Namespace) -> int:
    from world.scenario_render import write_png
    from world.scenarios import to_scenario

    episode = _sampled("render", args.scenario, args.seed)
    if episode is None:
        return 2
    try:
        print(write_png(to_scenario(episode), args.out))
    except OSError as exc:
        print(f"bcssn-sim scenario render: {exc}", file=sys.stderr)
        return 1
    return 0


def _schema(args: argparse.Namespace) -> int:
    from world.scenario_format import schema_text, write_schema

    return print_or_write_schema(args.out, schema_text, write_schema)
