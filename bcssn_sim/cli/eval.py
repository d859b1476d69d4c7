"""``bcssn-sim eval``: ``demo``'s closed-loop run with ADE/FDE against the expert, or l5kit's protocol on
logged scenes (``--replay``)."""

import argparse

from bcssn_sim import settings
from bcssn_sim.cli.demo import add_closed_loop_arguments, run_config

HELP = "closed-loop evaluation of a planner over the scenario suite (demo's JSON plus ADE/FDE)"
DEFAULT_EPISODES = 50


def configure(parser: argparse.ArgumentParser) -> None:
    add_closed_loop_arguments(parser, settings.RUN)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bcssn_sim.run.closed_loop import run_closed_loop, run_replay

    config = run_config(args, settings.RUN, "eval")
    if config is None:
        return 2
    if config.replay is not None:
        return run_replay(config)
    return run_closed_loop(config, reference_planner="expert", default_episodes=DEFAULT_EPISODES)
