"""``bcssn-sim lane-keeping``: open-loop probe of how a planner's plan answers an offset and a heading error
from its lane (``world.lane_keeping``)."""

import argparse
import sys
from pathlib import Path

from bcssn_sim import settings
from bcssn_sim.cli.arguments import non_negative_int, positive_int

HELP = "open-loop probe: how a planner's plan answers an offset and a heading error from its lane"


def configure(parser: argparse.ArgumentParser) -> None:
    for section in (settings.PLANNER_CHOICE, settings.PLANNER_RUNTIME, settings.CACHE):
        settings.add_arguments(parser, section)
    parser.add_argument(
        "--episodes", type=positive_int, default=10, metavar="N", help="episode starts to perturb (default 10)"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="S", help="episode i uses seed S + i")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the fit here")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from model.planners.registry import make_planner
    from world.lane_keeping import lane_keeping_response

    environ = settings.process_environment()
    try:
        choice = settings.from_arguments(settings.PLANNER_CHOICE, args, environ=environ)
        runtime = settings.planner_runtime(args, environ)
    except settings.SettingsError as exc:
        print(f"bcssn-sim lane-keeping: {exc}", file=sys.stderr)
        return 2
    planner = make_planner(choice.planner, choice.checkpoint, safety=choice.safety, runtime=runtime)
    checkpoint = None if choice.checkpoint is None else str(choice.checkpoint)
    response = lane_keeping_response(planner, args.episodes, args.seed, checkpoint=checkpoint)
    print(
        f"{choice.planner}{'' if checkpoint is None else f' ({checkpoint})'}: plan end y = "
        f"{response.offset_gain:+.3f} * offset_m {response.heading_gain_per_rad:+.2f} * heading_rad "
        f"{response.bias_m:+.3f} m (rms residual {response.residual_rms_m:.3f} m, {response.samples} plans)"
    )
    if args.json is not None:
        response.write(args.json)
    return 0
