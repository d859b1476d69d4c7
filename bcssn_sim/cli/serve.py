"""``bcssn-sim serve``: the planner server, a Zenoh router (or a peer of an existing router network)."""

import argparse
import logging
import signal
import sys
from pathlib import Path

from bcssn_sim.cli.arguments import (
    add_connect_argument,
    add_planner_arguments,
    add_recording_arguments,
    add_zenoh_config_argument,
    zenoh_endpoint,
)
from bridge.endpoints import DEFAULT_ENDPOINT

HELP = f"run the planner server (Zenoh router on {DEFAULT_ENDPOINT} by default)"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen",
        action="append",
        type=zenoh_endpoint,
        metavar="ENDPOINT",
        help=f"Zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})",
    )
    add_connect_argument(parser, "an existing Zenoh router network to join as a peer, instead of being the router")
    parser.add_argument(
        "--server-id",
        default=None,
        help="this server's id on the Zenoh network (default: host-pid-random; unique per process)",
    )
    parser.add_argument(
        "--idle-timeout",
        type=float,
        default=None,
        metavar="S",
        help="forget a world that holds no liveliness token after S seconds of silence (default 60)",
    )
    add_zenoh_config_argument(parser)
    add_planner_arguments(parser, default=None)
    add_recording_arguments(parser, viewer_default=None)
    parser.add_argument(
        "--reference-planner",
        default=None,
        help="also run this planner on every step and report ADE/FDE against it (e.g. expert)",
    )
    parser.add_argument(
        "--planner-budget-ms",
        type=float,
        default=None,
        metavar="MS",
        help="a plan slower than this answers its worlds planner_timeout (default 2000; 0: no limit; "
        "env BCSSN_PLANNER_BUDGET_MS)",
    )
    parser.add_argument(
        "--stats-json", type=Path, help="write the server's own figures (batches, ADE/FDE) here on exit"
    )
    parser.add_argument("--log-level", default="INFO")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from model.planners.registry import make_planner
    from server.server import Server
    from server.settings import ServerSettings

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    given = {field: getattr(args, flag) for flag, field in _SERVE_SETTINGS.items() if getattr(args, flag) is not None}
    if args.no_record:
        given["recording"] = False
    try:
        settings = ServerSettings(**given)
    except ValidationError as exc:  # a flag or BCSSN_* variable out of range: which, and why, in one line
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        print(f"bcssn-sim serve: {problems}", file=sys.stderr)
        return 2
    try:
        planner = make_planner(settings.planner, settings.checkpoint, safety=settings.safety)
    except (ValueError, FileNotFoundError) as exc:  # a name, file or plug-in the user got wrong: say which
        print(f"bcssn-sim serve: {exc}", file=sys.stderr)
        return 2
    reference = make_planner(args.reference_planner) if args.reference_planner else None
    recorder = None
    if settings.recording:
        from server.recording import SessionRecorder, ViewerError

        try:
            recorder = SessionRecorder(name=planner.name, path=settings.record, viewer=settings.viewer)
        except ViewerError as exc:  # e.g. no `rerun` binary, or the viewer's port is taken
            print(f"bcssn-sim serve: --viewer {settings.viewer}: {exc}", file=sys.stderr)
            return 2
    server = Server(settings, planner, recorder=recorder, reference_planner=reference)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: server.request_stop())
    with server:
        print(settings.ready_line(planner.name, server.server_id, recorder.path if recorder else None), flush=True)
        server.wait()
    if args.stats_json:
        server.stats().write(args.stats_json)
    if server.failure is not None:
        print(
            f"bcssn-sim serve: the planning loop failed ({type(server.failure).__name__}: {server.failure}); "
            "exiting so that a supervisor can restart the server",
            file=sys.stderr,
        )
        return 1
    return 0


# serve's flag -> the ServerSettings field it overrides when given
_SERVE_SETTINGS = {
    "listen": "listen",
    "connect": "connect",
    "server_id": "server_id",
    "idle_timeout": "idle_timeout_s",
    "zenoh_config": "zenoh_config",
    "planner": "planner",
    "checkpoint": "checkpoint",
    "safety": "safety",
    "record": "record",
    "viewer": "viewer",
    "planner_budget_ms": "planner_budget_ms",
}
