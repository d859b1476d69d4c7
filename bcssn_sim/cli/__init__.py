"""``bcssn-sim``: one console script, one sub-command per job.

The rule: every sub-command is one module of this package, named after the command (``lane-keeping`` is
``lane_keeping``), and every one of them exposes the same two names: ``HELP`` (its one-line help) and
``configure(parser) -> None``, which adds its arguments and sets ``run`` (``args -> exit status``).
The library packages (server, world, model, calibration, unity_protocol, bridge) define no parsers or flags.
Heavy imports (torch, zenoh, rerun, onnxruntime) happen inside ``run`` so that ``--help`` is instant.
The command modules are imported here explicitly: a module that does not import is an error, not a
command marked unavailable.
"""

import argparse
from types import ModuleType

from bcssn_sim.cli import (
    calibrate,
    csharp_client,
    demo,
    export,
    lane_keeping,
    planners,
    protocol,
    raster,
    replan,
    replay,
    report,
    scenario,
    scenarios,
    secure_setup,
    serve,
    train,
    wirelog,
    world,
)
from bcssn_sim.cli import eval as eval_command

COMMANDS: dict[str, ModuleType] = {
    "serve": serve,
    "world": world,
    "demo": demo,
    "eval": eval_command,
    "lane-keeping": lane_keeping,
    "planners": planners,
    "report": report,
    "train": train,
    "export": export,
    "raster": raster,
    "calibrate": calibrate,
    "replay": replay,
    "replan": replan,
    "secure-setup": secure_setup,
    "protocol": protocol,
    "csharp-client": csharp_client,
    "wirelog": wirelog,
    "scenario": scenario,
    "scenarios": scenarios,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bcssn-sim", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        module.configure(sub.add_parser(name, help=module.HELP, description=module.HELP))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.run(args) or 0)
