"""``bcssn-sim serve``: the planner server, a Zenoh router (or a peer of an existing router network)."""

import argparse
import logging
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bcssn_sim import settings
from bcssn_sim.cli.arguments import existing_file
from bridge.endpoints import DEFAULT_ENDPOINT

if TYPE_CHECKING:
    from server.settings import ServedSettings

HELP = f"run the planner server (Zenoh router on {DEFAULT_ENDPOINT} by default)"


def configure(parser: argparse.ArgumentParser) -> None:
    for section in (settings.SERVER, settings.PLANNER_RUNTIME, settings.CACHE):
        settings.add_arguments(parser, section)
    parser.add_argument(
        "--settings",
        type=existing_file,
        default=None,
        metavar="FILE.json",
        help="the server's settings and planner runtime as one JSON file (what eval and demo hand their server); "
        "the BCSSN_* variables are then not read, flags given beside it still apply",
    )
    parser.add_argument(
        "--stats-json", type=Path, help="write the server's own figures (batches, ADE/FDE) here on exit"
    )
    parser.add_argument("--log-level", default="INFO")
    parser.set_defaults(run=run)


def served_settings(args: argparse.Namespace) -> "ServedSettings":
    """The environment (or ``--settings``'s file) under the flags given; a bad value is a SettingsError."""
    from pydantic import ValidationError

    from server.settings import ServedSettings

    if args.settings is None:
        environ = settings.process_environment()
        return ServedSettings(
            server=settings.from_arguments(settings.SERVER, args, environ=environ),
            planner_runtime=settings.planner_runtime(args, environ),
        )
    try:
        given = ServedSettings.model_validate_json(args.settings.read_text())
    except ValidationError as exc:
        raise settings.SettingsError(f"--settings {args.settings}: {exc.errors()[0]['msg']}") from None
    return ServedSettings(
        server=settings.from_arguments(settings.SERVER, args, given.server.model_dump()),
        planner_runtime=settings.from_arguments(settings.PLANNER_RUNTIME, args, given.planner_runtime.model_dump()),
    )


def run(args: argparse.Namespace) -> int:
    from model.planners.registry import make_planner
    from server.server import Server

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        served = served_settings(args)
    except settings.SettingsError as exc:  # a flag or BCSSN_* variable out of range: which, and why, in one line
        print(f"bcssn-sim serve: {exc}", file=sys.stderr)
        return 2
    config, runtime = served.server, served.planner_runtime
    try:
        planner = make_planner(config.planner, config.checkpoint, safety=config.safety, runtime=runtime)
    except (ValueError, FileNotFoundError) as exc:  # a name, file or plug-in the user got wrong: say which
        print(f"bcssn-sim serve: {exc}", file=sys.stderr)
        return 2
    reference = make_planner(config.reference_planner, runtime=runtime) if config.reference_planner else None
    recorder = None
    if config.recording:
        from server.recording import SessionRecorder, ViewerError

        try:
            recorder = SessionRecorder(name=planner.name, path=config.record, viewer=config.viewer)
        except ViewerError as exc:  # e.g. no `rerun` binary, or the viewer's port is taken
            print(f"bcssn-sim serve: --viewer {config.viewer}: {exc}", file=sys.stderr)
            return 2
    wire_log = None
    if config.record_wire is not None:
        from server.wirelog import WireLogWriter, wire_log_session

        wire_log = WireLogWriter(config.record_wire, wire_log_session(planner, config, runtime))
    server = Server(config, planner, recorder=recorder, reference_planner=reference, wire_log=wire_log)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: server.request_stop())
    with server:
        print(config.ready_line(planner.name, server.server_id, recorder.path if recorder else None), flush=True)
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
