"""``bcssn-sim report``: the paper's Table 1 (collisions per 1000 miles, front / side / rear / total, each
with its exact 95 % interval) from ``bcssn-sim eval --json`` results, as markdown and JSON; optionally with
each planner's lane-keeping gains (``bcssn-sim lane-keeping --json``), which explain much of what a learned
planner hits. Rows whose total intervals overlap are marked: the data do not rank them."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the evaluation package loads scipy: imported in run, so that --help stays instant
    from model.evaluation.lane_keeping import LaneKeepingResponse
    from model.evaluation.result import EvalResult

HELP = "the paper's Table 1 (collisions per 1000 miles by type) and the driving scores from eval JSON files"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", nargs="+", type=Path, help="eval JSON files (bcssn-sim eval --json), in table order")
    parser.add_argument("--out", type=Path, required=True, help="writes OUT.md and OUT.json")
    parser.add_argument(
        "--lane-keeping",
        nargs="+",
        type=Path,
        default=None,
        metavar="PROBE",
        help="bcssn-sim lane-keeping --json files, one per result, in the same order",
    )
    parser.add_argument("--note", default="", help="text printed under the table in the markdown")
    parser.add_argument(
        "--by-scenario",
        action="store_true",
        help="a second table: each result's episodes split by scenario (where the collisions happened)",
    )
    parser.add_argument(
        "--metrics",
        action="store_true",
        help="a table of every driving term (route, lanes, rules, comfort, time to collision, fault, nuPlan's and "
        "CARLA's scores and their terms) with its 95%% interval, per result (and per scenario with --by-scenario); "
        "with the expert's result among RESULTS, progress vs the expert on the same episodes",
    )
    parser.add_argument(
        "--paper",
        action="append",
        default=[],
        type=_paper_cell,
        metavar="ROW=FIGURES",
        help="a published figure for row ROW (its name in the table), shown in a column of its own that says "
        "it is the paper's, on l5kit, not ours, e.g. --paper 'BCSSN (bcssn_t)=3.7' (repeatable)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from model.evaluation.lane_keeping import LaneKeepingResponse
    from model.evaluation.result import EvalResult
    from model.evaluation.table import table

    try:
        results = [_read(EvalResult, path, "eval result (bcssn-sim eval --json)") for path in args.results]
        probes = (
            None
            if args.lane_keeping is None
            else [
                _read(LaneKeepingResponse, path, "lane-keeping probe (bcssn-sim lane-keeping --json)")
                for path in args.lane_keeping
            ]
        )
        text = table(
            results, probes, args.note, paper=dict(args.paper), by_scenario=args.by_scenario, metrics=args.metrics
        ).write(args.out)
    except (OSError, ValueError) as exc:
        print(f"bcssn-sim report: {exc}", file=sys.stderr)
        return 2
    print(text, end="")
    return 0


def _paper_cell(text: str) -> tuple[str, str]:
    row, sep, figures = text.partition("=")
    if not sep or not row.strip() or not figures.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not ROW=FIGURES")
    return row.strip(), figures.strip()


def _read(model: type[EvalResult] | type[LaneKeepingResponse], path: Path, what: str):
    from pydantic import ValidationError

    try:
        return model.read(path)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()[:3])
        raise ValueError(f"{path} is not a bcssn-sim {what}: {problems}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a bcssn-sim {what}: not UTF-8 text (a binary file?)") from None
