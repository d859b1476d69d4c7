"""``bcssn-sim planners``: every planner name the server can be started with, where it comes from, and
whether it needs a raster."""

import argparse
import json
from pathlib import Path

from model.files import atomic_write
from model.planners.base import PLANNER_API_VERSION
from model.planners.registry import BUILTINS, ENTRY_POINT_GROUP, PlannerEntry, make_planner, plugin_entries

HELP = "list the planners (built-in, installed plug-ins) and whether each needs a raster"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the list as JSON here")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    rows = [_row(entry) for entry in [*BUILTINS.values(), *plugin_entries()]]
    width = max(len(row["name"]) for row in rows)
    print(
        f"planner API {PLANNER_API_VERSION}; plug-ins: entry points in {ENTRY_POINT_GROUP!r}, "
        f"or --planner package.module:factory"
    )
    print(f"{'name':<{width}}  needs_raster  origin")
    for row in rows:
        print(
            f"{row['name']:<{width}}  {_flag(row['needs_raster']):<12}  {row['origin']}"
            + (f"  [{row['note']}]" if row["note"] else "")
        )
    if args.json is not None:
        atomic_write(args.json, (json.dumps(rows, indent=2) + "\n").encode())
    return 0


def _row(entry: PlannerEntry) -> dict:
    needs_raster, note = entry.needs_raster, entry.description
    if not entry.builtin:
        needs_raster, note = _plugin_needs_raster(entry)
    return {"name": entry.name, "origin": entry.origin, "needs_raster": needs_raster, "note": note}


def _plugin_needs_raster(entry: PlannerEntry) -> tuple[bool | None, str]:
    """A plug-in's ``needs_raster``: the factory's own attribute (a planner class has it), else the planner's,
    built without a checkpoint; a plug-in that cannot be loaded is listed with the reason."""
    if entry.name in BUILTINS:
        return None, "shadowed by the built-in of this name: not reachable"
    try:
        declared = getattr(entry.load(), "needs_raster", None)
        if isinstance(declared, bool):
            return declared, ""
        return make_planner(entry.name).needs_raster, ""
    except Exception as exc:  # a broken plug-in is listed, not fatal to the listing
        return None, f"not loadable without a checkpoint: {type(exc).__name__}: {exc}"


def _flag(value: bool | None) -> str:
    return "?" if value is None else "yes" if value else "no"
