"""``bcssn-sim scenarios``: the scenarios this installation knows, built-in and installed, and where each comes
from (an installed package ships files through the ``bcssn_sim.scenarios`` entry-point group, docs/scenarios.md)."""

import argparse
import sys

HELP = "list the built-in scenarios and those installed packages ship, with where each comes from"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from world.scenario_loading import ScenarioFileError, installed_scenario_files, load_scenario
    from world.scenarios import BUILTIN_SOURCE, builtin_catalogue

    builtin = builtin_catalogue()
    rows = [
        (name, f"{BUILTIN_SOURCE} ({entry.path})", entry.scenario.description)
        for name, entry in builtin.entries.items()
    ]
    broken = []
    for item in installed_scenario_files():
        if item.path is None:
            broken.append(f"{item.source}: {item.error}")
            continue
        try:
            scenario = load_scenario(item.path)
        except ScenarioFileError as exc:
            broken.append(f"{item.source}: {exc}")
            continue
        rows.append((scenario.name, f"{item.source} ({item.path})", scenario.description))
    width = max(len(name) for name, _, _ in rows)
    for name, source, description in rows:
        print(f"{name:<{width}}  {source}" + (f"\n{'':<{width}}  {description}" if description else ""))
    print(f"default suite (--scenario all): {', '.join(builtin.suite)}")
    for line in broken:
        print(f"not usable: {line}", file=sys.stderr)
    return 1 if broken else 0
