"""``bcssn-sim world``: run the headless mock world against a server and print the collision table."""

import argparse
import contextlib
import logging
import os
import sys
from pathlib import Path

from bridge.session import DEFAULT_ENDPOINT, add_zenoh_config_argument

log = logging.getLogger(__name__)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", default=None, metavar="ENDPOINT",
                        help=f"the server's Zenoh endpoint (default {DEFAULT_ENDPOINT}, or those of --zenoh-config)")
    parser.add_argument("--world-id", default=None, help="this world's id on the wire (default mock-<pid>)")
    parser.add_argument("--scenario", default="all", metavar="NAME|all",
                        help="one scenario of the suite, or all of them in turn (default all)")
    parser.add_argument("--episodes", type=int, default=10, metavar="N")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="episode i uses seed S + i")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the aggregate metrics here")
    parser.add_argument("--record", type=Path, default=None, metavar="DIR|PATH.zarr",
                        help="record the episodes, perturbing the ego (serve the expert for this): DIR becomes an "
                             "l5kit dataset directory (zarr, semantic_map/semantic_map.pb, meta.json) that l5kit "
                             "opens as it is; a path ending in .zarr is the zarr alone")
    parser.add_argument("--planner-name", default=None,
                        help="planner label in the JSON (default: the planner the server reports)")
    parser.add_argument("--ego-model", choices=("kinematic", "dynamic"), default="kinematic",
                        help="kinematic: follow the planned trajectory; dynamic: forces from the action's controls")
    parser.add_argument("--perception", choices=("privileged", "camera"), default="privileged",
                        help="camera: also send a front camera's pixel detections, and ask the server to plan on them")
    parser.add_argument("--pixel-noise", type=float, default=1.0, metavar="PX",
                        help="std of the camera detections' pixel noise (default 1.0)")
    parser.add_argument("--retry-deadline", type=float, default=120.0, metavar="S",
                        help="how long to keep retrying (with backoff) while no server answers before giving up; the "
                             "finished episodes are written to --json all the same (default 120)")
    add_zenoh_config_argument(parser)
    parser.add_argument("--replay", type=Path, default=None, metavar="DATA",
                        help="replay logged l5kit scenes (a zarr or dataset directory) instead of the scenario suite: "
                             "logged agents, the ego moved by the plan; l5kit's closed-loop metrics")
    parser.add_argument("--scenes", default=":", metavar="A:B", help="with --replay: the scenes to replay (default all)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.replay is not None:
        from world.replay import run_replay

        return run_replay(args)
    from bridge.client import ServerUnavailable, WorldClient
    from unity_protocol.messages import VehicleParams, WorldHello
    from world.camera import CameraConfig
    from world.ego import EGO_MODELS
    from world.metrics import aggregate, format_table
    from world.recording import EpisodeRecorder
    from world.runner import RunInterrupted, run_episodes
    from world.scenarios import SCENARIOS, suite_schedule
    from world.sim import MockWorld

    if args.scenario != "all" and args.scenario not in SCENARIOS:
        print(f"unknown scenario {args.scenario!r}; known: all, {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING)
    vehicle = VehicleParams()
    hello = WorldHello(world_id=args.world_id or f"mock-{os.getpid()}", world_name="mock-world", vehicle=vehicle,
                       perception=args.perception)
    camera = CameraConfig(pixel_noise_px=args.pixel_noise) if args.perception == "camera" else None
    world = MockWorld(vehicle, EGO_MODELS[args.ego_model](vehicle), camera)
    schedule = suite_schedule(args.scenario, args.episodes, args.seed)
    client = WorldClient(hello, connect=[args.connect] if args.connect else None, reconnect_deadline_s=args.retry_deadline,
                         zenoh_config=args.zenoh_config)
    try:
        with client, _writer(args.record) as writer:
            planner = args.planner_name or client.server_info.planner
            if writer is not None and planner != "expert":
                log.warning("recording with planner %r; training data should come from the expert", planner)
            recorder = None if writer is None else EpisodeRecorder(writer)
            episodes = run_episodes(client, world, schedule, recorder, progress=not args.no_progress)
    except ServerUnavailable as exc:
        done = exc.episodes if isinstance(exc, RunInterrupted) else []
        print(f"bcssn-sim world: gave up after {args.retry_deadline:.0f} s without a server ({exc}); "
              f"{len(done)} of {len(schedule)} episodes finished", file=sys.stderr)
        if done:
            _write_summary(args, aggregate(args.planner_name or _planner_of(client), done))
        return 3
    summary = aggregate(planner, episodes)
    print(format_table(summary))
    _write_summary(args, summary)
    return 0


def _planner_of(client) -> str:
    return client.server_info.planner if client.server_info is not None else "unknown"


def _write_summary(args: argparse.Namespace, summary) -> None:
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(summary.model_dump_json(indent=2) + "\n")


def _writer(path: Path | None) -> contextlib.AbstractContextManager:
    """The episode writer for ``--record`` (refuses an existing path), or nothing."""
    if path is None:
        return contextlib.nullcontext()
    if path.suffix == ".zarr":
        from model.data.writer import ZarrEpisodeWriter

        return ZarrEpisodeWriter(path)
    from model.data.dataset_dir import DatasetWriter

    return DatasetWriter(path)


def configure_lane_keeping(parser: argparse.ArgumentParser) -> None:
    from model.planners.registry import add_planner_arguments

    add_planner_arguments(parser)
    parser.add_argument("--episodes", type=int, default=10, metavar="N", help="episode starts to perturb (default 10)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="episode i uses seed S + i")
    parser.add_argument("--json", type=Path, default=None, metavar="PATH", help="write the fit here")
    parser.set_defaults(run=run_lane_keeping)


def run_lane_keeping(args: argparse.Namespace) -> int:
    import json

    from model.planners.registry import make_planner
    from world.lane_keeping import lane_keeping_response

    planner = make_planner(args.planner, args.checkpoint, safety=args.safety)
    response = lane_keeping_response(planner, args.episodes, args.seed)
    print(f"{args.planner}{'' if args.checkpoint is None else f' ({args.checkpoint})'}: plan end y = "
          f"{response.offset_gain:+.3f} * offset_m {response.heading_gain_per_rad:+.2f} * heading_rad "
          f"{response.bias_m:+.3f} m (rms residual {response.residual_rms_m:.3f} m, {response.samples} plans)")
    if args.json is not None:
        record = {"planner": args.planner, "checkpoint": None if args.checkpoint is None else str(args.checkpoint),
                  "episodes": args.episodes, "seed": args.seed, **response.as_dict()}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    return 0
