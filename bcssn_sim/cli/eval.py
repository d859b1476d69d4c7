"""``bcssn-sim eval``: ``demo``'s closed-loop run with ADE/FDE against the expert, or l5kit's protocol on
logged scenes (``--replay``)."""

import argparse
from pathlib import Path

from bcssn_sim.cli.demo import add_closed_loop_arguments

HELP = "closed-loop evaluation of a planner over the scenario suite (demo's JSON plus ADE/FDE)"


def configure(parser: argparse.ArgumentParser) -> None:
    add_closed_loop_arguments(parser, default_episodes=50)
    parser.add_argument(
        "--replay",
        type=Path,
        default=None,
        metavar="DATA",
        help="l5kit's closed-loop protocol instead of the suite: replay the logged scenes of DATA (a "
        "zarr or dataset directory) with the planner driving the ego; --json gets the replay "
        "summary",
    )
    parser.add_argument(
        "--scenes", default=":", metavar="A:B", help="with --replay: the scenes to replay (default all)"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from bcssn_sim.run.closed_loop import run_closed_loop, run_replay

    if args.replay is not None:
        return run_replay(args)
    return run_closed_loop(args, reference_planner="expert")
