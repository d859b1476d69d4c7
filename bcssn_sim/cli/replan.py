"""``bcssn-sim replan LOG``: run a planner on every observation of a wire log (``serve --record-wire``), open
loop, beside what the server answered then.

bcssn-sim replan runs/wire --planner bcssn                        # the planner that drove: every action again?
bcssn-sim replan runs/wire/w0/ep000003.bcwl --planner expert --json out/replan.json --rrd out/replan.rrd

Per step: the new plan, the logged plan, their displacement, what the safety layer would have said of the new
plan, and whether the new action is the logged one to the byte (``server.replan``). The planner runs on one
thread unless ``--planner-threads`` says otherwise (ONNX Runtime on one thread plans bit for bit alike whatever
the batch). Exit code 0; 1 with ``--expect-identical`` when an action differs; 2 for a log or planner that
cannot be used.
"""

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bcssn_sim import settings

if TYPE_CHECKING:
    from model.planners.runtime import PlannerRuntime
    from server.pipeline import StepResult
    from server.recording import SessionRecorder
    from server.replan import ReplannedStep, StepHook
    from server.settings import ServerSettings
    from server.wirelog import LoggedEpisode, LoggedStep

HELP = "re-plan a wire log with any planner: per-step new vs logged plans, displacement, safety verdicts"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, metavar="LOG", help="a wire log file (.bcwl) or a directory of them")
    for section in (settings.PLANNER_CHOICE, settings.PLANNER_RUNTIME, settings.CACHE):
        settings.add_arguments(parser, section)
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="write every step's comparison here")
    parser.add_argument(
        "--rrd", type=Path, default=None, metavar="OUT", help="a Rerun recording with both plans in one view"
    )
    parser.add_argument(
        "--expect-identical",
        action="store_true",
        help="exit 1 unless every re-planned action is the logged one (the reproducibility check)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from model.planners.registry import PlannerLoadError, make_planner
    from server.replan import replan
    from server.wirelog import WireLogError, log_files, read_episodes

    if not args.log.exists() or not log_files(args.log):
        print(f"bcssn-sim replan: no wire log at {args.log}", file=sys.stderr)
        return 2
    try:
        choice, runtime = _planner_settings(args)
        episodes = read_episodes(args.log)
        planner = make_planner(choice.planner, choice.checkpoint, safety=choice.safety, runtime=runtime)
    except (settings.SettingsError, WireLogError, PlannerLoadError, ValueError, FileNotFoundError) as exc:
        print(f"bcssn-sim replan: {exc}", file=sys.stderr)
        return 2
    recorder = None
    if args.rrd is not None:
        from server.recording import SessionRecorder

        recorder = SessionRecorder(path=args.rrd, name=f"replan-{planner.name}")
    try:
        result = replan(
            episodes,
            planner,
            choice.planner,
            choice.checkpoint,
            choice.safety,
            runtime,
            on_step=None if recorder is None else _recording(recorder, planner.name),
        )
        if recorder is not None:
            for episode in episodes:
                if episode.end is not None:
                    recorder.log_episode_end(episode.world_id, episode.end, planner.name)
    except ValueError as exc:
        print(f"bcssn-sim replan: {exc}", file=sys.stderr)
        return 2
    finally:
        if recorder is not None:
            recorder.close()
    print(result.summary())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(result.model_dump_json(indent=1) + "\n")
        print(f"per-step comparison written to {args.json}")
    if recorder is not None:
        print(f"recording written to {recorder.path} (bcssn-sim replay {recorder.path})")
    if args.expect_identical and result.identical_steps != result.steps:
        return 1
    return 0


def _planner_settings(args: argparse.Namespace) -> "tuple[ServerSettings, PlannerRuntime]":
    """The planner asked for and its runtime: one thread unless the flags or variables say otherwise."""
    environ = settings.process_environment()
    runtime = settings.planner_runtime(args, environ)
    one_thread = runtime if runtime.threads is not None else runtime.model_copy(update={"threads": 1})
    return settings.from_arguments(settings.PLANNER_CHOICE, args, environ=environ), one_thread


def _recording(recorder: "SessionRecorder", planner_name: str) -> "StepHook":
    """The step hook that draws the logged step (as the server recorded it) and the new plan beside it."""
    from bridge.convert import road_map_from_message
    from unity_protocol.messages import Action

    started: set[tuple[str, int]] = set()

    def on_step(episode: "LoggedEpisode", logged: "LoggedStep", result: "StepResult", step: "ReplannedStep") -> None:
        key = (episode.world_id, episode.episode_id)
        if key not in started:
            started.add(key)
            logged_planner = episode.header.get("planner", {}).get("name", "?")
            recorder.log_episode_start(
                episode.world_id,
                episode.episode_id,
                episode.scenario or "unknown",
                episode.seed if episode.seed is not None else -1,
                f"{logged_planner} (logged) vs {planner_name}",
                road_map=None if episode.map_message is None else road_map_from_message(episode.map_message),
            )
        if isinstance(logged.answer, Action):
            recorder.log_step(logged.observation, logged.answer, result.raster, result.forces_n)
        recorder.log_replan(logged.observation, result.action, step.ade_m, step.safety)

    return on_step
