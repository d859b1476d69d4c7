"""``bcssn-sim demo``: a server and mock-world processes over Zenoh on loopback, the scenario suite, the table.

``eval`` takes the same arguments (``add_closed_loop_arguments``); the run itself is
``bcssn_sim.run.closed_loop``'s.
"""

import argparse
from pathlib import Path

from bcssn_sim.cli.arguments import (
    add_mock_world_arguments,
    add_planner_arguments,
    add_recording_arguments,
    add_zenoh_config_argument,
    existing_file,
    non_negative_int,
    planner_device_name,
    positive_int,
    positive_miles,
    world_count,
    zenoh_endpoint,
)
from model.planners.base import DEFAULT_MICRO_BATCH

HELP = "start a server and a mock world as two processes, run the scenario suite, print the table"


def configure(parser: argparse.ArgumentParser) -> None:
    add_closed_loop_arguments(parser, default_episodes=10)
    parser.set_defaults(run=run)


def add_closed_loop_arguments(parser: argparse.ArgumentParser, default_episodes: int) -> None:
    add_planner_arguments(parser)
    add_recording_arguments(parser)
    how_many = parser.add_mutually_exclusive_group()
    how_many.add_argument(
        "--episodes",
        type=positive_int,
        default=default_episodes,
        help=f"run episodes 0 .. N-1 of the suite (default {default_episodes}; see --miles)",
    )
    how_many.add_argument(
        "--miles",
        type=positive_miles,
        default=None,
        metavar="M",
        help="instead of --episodes: run episodes in id order until the finished ones 0 .. K-1 "
        "cover at least M miles (K does not depend on --worlds)",
    )
    parser.add_argument(
        "--worlds",
        type=world_count,
        default=None,
        metavar="N",
        help="concurrent worlds, each with its own world id (default 2 per core, at most 64; 1 with --record-zarr)",
    )
    parser.add_argument(
        "--world-processes",
        type=positive_int,
        default=None,
        metavar="P",
        help="spread the worlds over P `bcssn-sim world` processes (default one per two cores; at most one per world)",
    )
    parser.add_argument(
        "--planner-threads",
        type=positive_int,
        default=None,
        metavar="T",
        help="the server's torch / ONNX Runtime threads (default: the cores the world processes leave)",
    )
    parser.add_argument(
        "--planner-micro-batch",
        type=positive_int,
        default=None,
        metavar="K",
        help="a CPU network planner runs each batch of worlds in forward calls of at most K rasters (default "
        f"{DEFAULT_MICRO_BATCH}: whole batches of 16 to 64 cost more per raster; bench/bench_micro_batch.py)",
    )
    parser.add_argument(
        "--planner-device",
        type=planner_device_name,
        default=None,
        metavar="DEV",
        help="where the server runs a network planner: cpu (default, ONNX Runtime), cuda, cuda:N or mps "
        "(torch, whole batches; refused at the server's start where torch has no such device)",
    )
    parser.add_argument("--label", default=None, help="row name of this result in `bcssn-sim report`")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="episode i uses seed SEED+i")
    parser.add_argument("--scenario", default="all", help="one scenario of the suite, or all (cycled)")
    add_mock_world_arguments(parser, ego_model_default="dynamic")
    parser.add_argument("--json", type=Path, help="write the metrics here")
    parser.add_argument(
        "--resume",
        type=existing_file,
        default=None,
        metavar="RESULT.json",
        help="go on from an earlier --json result of the same planner, checkpoint, scenario, seed, ego model and "
        "perception (a stopped run's, or a finished one, to a larger --episodes / --miles): its finished "
        "episodes 0 .. K-1 are kept, the rest are run, and the result is rewritten there",
    )
    parser.add_argument(
        "--record-zarr",
        type=Path,
        help="the world records its episodes as l5kit zarr here, perturbing the ego (training data: "
        "use --planner expert)",
    )
    parser.add_argument(
        "--listen", type=zenoh_endpoint, default=None, help="server endpoint (default: a free port on 127.0.0.1)"
    )
    add_zenoh_config_argument(parser)


def run(args: argparse.Namespace) -> int:
    from bcssn_sim.run.closed_loop import run_closed_loop

    return run_closed_loop(args, reference_planner=None)
