"""``bcssn-sim demo``: a server and mock-world processes over Zenoh on loopback, the scenario suite, the table.

``eval`` takes the same arguments; both are flags generated from ``RunConfig``, the run's server settings and
its planner runtime (``bcssn_sim.settings``); the run itself is ``bcssn_sim.run.closed_loop``'s.
"""

import argparse
import sys

from bcssn_sim import settings

HELP = "start a server and a mock world as two processes, run the scenario suite, print the table"
DEFAULT_EPISODES = 10


def configure(parser: argparse.ArgumentParser) -> None:
    add_closed_loop_arguments(parser, settings.DEMO)
    parser.set_defaults(run=run)


def add_closed_loop_arguments(parser: argparse.ArgumentParser, section: settings.Section) -> None:
    for part in (section, settings.RUN_SERVER, settings.PLANNER_RUNTIME, settings.CACHE):
        settings.add_arguments(parser, part)


def run_config(args: argparse.Namespace, section: settings.Section, command: str) -> "settings.RunConfig | None":
    """The run's config from the flags and ``BCSSN_*`` variables; None (said in one line) when a value is off."""
    try:
        return settings.run_config(section, args, settings.process_environment(), {})
    except settings.SettingsError as exc:
        print(f"bcssn-sim {command}: {exc}", file=sys.stderr)
        return None


def run(args: argparse.Namespace) -> int:
    from bcssn_sim.run.closed_loop import run_closed_loop

    config = run_config(args, settings.DEMO, "demo")
    return 2 if config is None else run_closed_loop(config, reference_planner=None, default_episodes=DEFAULT_EPISODES)
