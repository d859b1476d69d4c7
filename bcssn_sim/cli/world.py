"""``bcssn-sim world``: run the headless mock world (or, with ``--replay``, logged l5kit scenes) against a
server and print the collision table (or l5kit's closed-loop metrics)."""

import argparse
import contextlib
import logging
import os
import sys
from pathlib import Path

from bcssn_sim.cli.arguments import (
    add_connect_argument,
    add_mock_world_arguments,
    add_zenoh_config_argument,
    existing_file,
    non_negative_int,
    positive_int,
    world_count,
)
from bridge.endpoints import DEFAULT_ENDPOINT

HELP = "run the headless mock world against a server, optionally recording episodes"


def configure(parser: argparse.ArgumentParser) -> None:
    add_connect_argument(
        parser, f"the server, or a router of its network (default {DEFAULT_ENDPOINT}, or those of --zenoh-config)"
    )
    parser.add_argument("--world-id", default=None, help="this world's id on the wire (default mock-<pid>)")
    parser.add_argument(
        "--scenario",
        default="all",
        metavar="NAME|all",
        help="one scenario of the suite, or all of them in turn (default all)",
    )
    parser.add_argument(
        "--scenario-file",
        action="append",
        type=existing_file,
        default=[],
        metavar="FILE",
        help="a scenario file (repeatable): the suite is --suite's scenarios, then these files (docs/scenarios.md)",
    )
    parser.add_argument(
        "--suite", type=existing_file, default=None, metavar="FILE", help="a suite file: scenarios with weights"
    )
    parser.add_argument("--episodes", type=positive_int, default=10, metavar="N")
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="S", help="episode i uses seed S + i")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the aggregate metrics here")
    parser.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR|PATH.zarr",
        help="record the episodes, perturbing the ego (serve the expert for this): DIR becomes an "
        "l5kit dataset directory (zarr, semantic_map/semantic_map.pb, meta.json) that l5kit "
        "opens as it is; a path ending in .zarr is the zarr alone",
    )
    parser.add_argument(
        "--planner-name", default=None, help="planner label in the JSON (default: the planner the server reports)"
    )
    add_mock_world_arguments(parser, ego_model_default="kinematic")
    parser.add_argument(
        "--pixel-noise",
        type=float,
        default=1.0,
        metavar="PX",
        help="std of the camera detections' pixel noise (default 1.0)",
    )
    parser.add_argument(
        "--retry-deadline",
        type=float,
        default=120.0,
        metavar="S",
        help="how long to keep retrying (with backoff) while no server answers before giving up; the "
        "finished episodes are written to --json all the same (default 120)",
    )
    add_zenoh_config_argument(parser)
    parser.add_argument(
        "--replay",
        type=Path,
        default=None,
        metavar="DATA",
        help="replay logged l5kit scenes (a zarr or dataset directory) instead of the scenario suite: "
        "logged agents, the ego moved by the plan; l5kit's closed-loop metrics",
    )
    parser.add_argument(
        "--scenes", default=":", metavar="A:B", help="with --replay: the scenes to replay (default all)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--worlds",
        type=world_count,
        default=1,
        metavar="T",
        help="worlds in this process, each with world id WORLD_ID-k, on one Zenoh session: one pool (WorldPool, "
        "one ObservationBatch per step, pool id WORLD_ID-pool) for privileged perception without --record, else a "
        "thread per world",
    )
    parser.add_argument(
        "--episodes-from-stdin",
        action="store_true",
        help="run the episode ids read from stdin (one per line) and write each outcome as a JSON "
        "line on stdout, until stdin ends: how `bcssn-sim eval` drives its world processes",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.replay is not None:
        return run_replay(args)
    from bcssn_sim.run.worlds import (
        ClientOptions,
        collecting_report,
        range_source,
        serve_pool,
        serve_worlds,
        stdin_source,
        stdout_report,
        world_hellos,
    )
    from model.evaluation.result import EPISODE_SETTINGS, EvalResult, RunSettings
    from model.evaluation.table import format_table
    from unity_protocol.messages import VehicleParams, WorldHello
    from world.camera import CameraConfig
    from world.ego import EGO_MODELS
    from world.pool import WorldPool
    from world.recording import EpisodeRecorder
    from world.scenarios import run_catalogue, use_catalogue
    from world.sim import MockWorld

    try:  # the catalogue that make_scenario and episode_spec read in this process
        catalogue = run_catalogue(args.scenario_file, args.suite)
        catalogue.episode_spec(args.scenario, args.seed, 0)
    except ValueError as exc:  # an unknown scenario, or a scenario file's problems
        print(f"bcssn-sim world: {exc}", file=sys.stderr)
        return 2
    use_catalogue(catalogue)
    if args.record is not None and args.worlds != 1:
        print("--record writes one zarr from one world: use --worlds 1", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING)
    vehicle = VehicleParams()
    hello = WorldHello(world_id="unset", world_name="mock-world", vehicle=vehicle, perception=args.perception)
    pooled = args.perception == "privileged" and args.record is None  # a batch carries no camera frames
    hellos = world_hellos(args.world_id or f"mock-{os.getpid()}", args.worlds, hello, pool=pooled)
    camera = CameraConfig(pixel_noise_px=args.pixel_noise) if args.perception == "camera" else None

    def make_world() -> MockWorld:
        return MockWorld(vehicle, EGO_MODELS[args.ego_model](vehicle), camera)

    options = ClientOptions(
        connect=args.connect,
        retry_deadline_s=args.retry_deadline,
        zenoh_config=args.zenoh_config,
    )
    with _writer(args.record) as writer:
        recorder = None if writer is None else EpisodeRecorder(writer)

        def serve(source, report) -> list | None:
            try:
                if pooled:
                    pool = WorldPool(len(hellos), vehicle, EGO_MODELS[args.ego_model](vehicle))
                    return serve_pool(hellos, options, pool, args.scenario, args.seed, source, report)
                return serve_worlds(hellos, options, make_world, args.scenario, args.seed, source, report, recorder)
            except ConnectionError as exc:
                print(exc, file=sys.stderr)
                return None

        if args.episodes_from_stdin:
            return 0 if serve(stdin_source(), stdout_report()) is not None else 1
        report, done, failed = collecting_report(not args.no_progress, args.episodes)
        infos = serve(range_source(args.episodes), report)
    if infos is None:
        return 1
    run_settings = RunSettings(
        **{name: getattr(args, name) for name in EPISODE_SETTINGS}, episodes_requested=args.episodes, worlds=args.worlds
    )
    result = EvalResult.build(
        args.planner_name or infos[0].planner, run_settings, done, missing_episodes=sorted(f.episode_id for f in failed)
    )
    print(format_table(result))
    if args.json is not None:
        result.write(args.json)
    for failure in failed:
        print(f"episode {failure.episode_id} failed: {failure.error}", file=sys.stderr)
    if any(failure.server_gone for failure in failed):
        print(
            f"bcssn-sim world: gave up after {args.retry_deadline:.0f} s without a server; {len(done)} of "
            f"{args.episodes} episodes finished (written to --json)",
            file=sys.stderr,
        )
        return 3
    return 1 if failed else 0


def _writer(path: Path | None) -> contextlib.AbstractContextManager:
    """The episode writer for ``--record`` (refuses an existing path), or nothing."""
    if path is None:
        return contextlib.nullcontext()
    if path.suffix == ".zarr":
        from model.data.writer import ZarrEpisodeWriter

        return ZarrEpisodeWriter(path)
    from model.data.dataset_dir import DatasetWriter

    return DatasetWriter(path)


def run_replay(args: argparse.Namespace) -> int:
    """``--replay DATA [--scenes A:B] [--json PATH]``: the logged scenes against the server at ``--connect``."""
    from bridge.client import WorldClient
    from model.data.dataset_dir import open_dataset
    from model.data.l5kit_zarr import DatasetError
    from model.evaluation.l5kit_closed_loop import format_summary, summarize
    from unity_protocol.messages import WorldHello
    from world.replay import ReplayError, ReplayWorld, parse_scenes, replay_scenes

    try:
        dataset = open_dataset(args.replay)
        scenes = parse_scenes(args.scenes, dataset.num_scenes)
    except (DatasetError, ReplayError) as error:
        print(f"bcssn-sim world --replay: {error}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING)
    hello = WorldHello(world_id=args.world_id or f"replay-{os.getpid()}", world_name="l5kit-replay")
    with WorldClient(
        hello, connect=args.connect, zenoh_config=args.zenoh_config, reconnect_deadline_s=args.retry_deadline
    ) as client:
        assert client.server_info is not None  # entering the client made the handshake
        planner = args.planner_name or client.server_info.planner
        summary = summarize(planner, replay_scenes(client, ReplayWorld(dataset), scenes, not args.no_progress))
    print(format_summary(summary))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(summary.model_dump_json(indent=2) + "\n")
    return 0
