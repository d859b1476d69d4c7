"""Closed-loop runs as separate processes: a server and mock-world processes talking over Zenoh on loopback.

``demo`` and ``eval`` share this: start ``bcssn-sim serve`` and ``--world-processes`` processes of
``bcssn-sim world`` (the worlds reach the server only through Zenoh, exactly as Unity would), hand out
episode ids to whichever world is free (``model.evaluation.dispatch``), stop the server, and write one
``EvalResult`` from the worlds' episode outcomes and the server's own figures (batching, ADE/FDE).
"""

import functools
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ParamSpec

from tqdm import tqdm

from bcssn_sim.run.config import RunConfig
from bcssn_sim.run.dispatch import Dispatcher, DispatchOutcome, EpisodeTarget
from bcssn_sim.run.processes import ServerStartError, child_env, cli_command, server_command, serving
from bridge.endpoints import free_endpoint
from model.evaluation.displacement import DisplacementSummary
from model.evaluation.episodes import EpisodeMetrics
from model.evaluation.result import EPISODE_SETTINGS, Batching, EvalResult, ProgressiveResult, ResumeError, RunSettings
from model.evaluation.table import format_table
from model.files import CheckpointDigests
from server.children import tied
from server.settings import ready_line_planner

if TYPE_CHECKING:  # the server module (and Zenoh) is imported only once a run has ended
    from server.server import ServerStats

P = ParamSpec("P")


def world_command(config: RunConfig, endpoint: str, worlds: int, process_index: int) -> list[str]:
    command = [
        "world",
        "--connect",
        endpoint,
        "--scenario",
        config.scenario,
        "--seed",
        str(config.seed),
        "--perception",
        config.perception,
        "--ego-model",
        config.ego_model,
        "--worlds",
        str(worlds),
        "--world-id",
        f"eval-{os.getpid()}-{process_index}",
        "--episodes-from-stdin",
        "--no-progress",
    ]
    if config.record_zarr:
        command += ["--record", str(config.record_zarr)]
    return cli_command(*command, *scenario_arguments(config), *_zenoh_config(config))


def scenario_arguments(config: RunConfig) -> list[str]:
    """The run's scenario files, for a world process to build the same catalogue."""
    files = [part for path in config.scenario_file for part in ("--scenario-file", str(path))]
    return files + ([] if config.suite is None else ["--suite", str(config.suite)])


def _zenoh_config(config: RunConfig) -> list[str]:
    return [] if config.zenoh_config is None else ["--zenoh-config", str(config.zenoh_config)]


def episode_target(config: RunConfig, default_episodes: int) -> EpisodeTarget:
    """The run's target; an unknown scenario or a bad scenario file fails here, not in every world."""
    from world.scenarios import run_catalogue  # the suite (and numpy) once a run starts, not for --help

    run_catalogue(config.scenario_file, config.suite).episode_spec(config.scenario, config.seed, 0)
    if config.miles is not None:
        return EpisodeTarget(miles=config.miles)
    return EpisodeTarget(episodes=config.episodes or default_episodes)


def _server_start_failure_exits_2(run: Callable[P, int]) -> Callable[P, int]:
    """A server that does not start is the server's own error above and one line, exit code 2."""

    @functools.wraps(run)
    def wrapped(*args: P.args, **kwargs: P.kwargs) -> int:
        try:
            return run(*args, **kwargs)
        except ServerStartError as exc:
            print(f"bcssn-sim: {exc}", file=sys.stderr)
            return 2

    return wrapped


@_server_start_failure_exits_2
def run_replay(config: RunConfig) -> int:
    """``eval --replay``: a server and one replay world (``world --replay``) as two processes over Zenoh."""
    endpoint = config.listen or free_endpoint()
    with tempfile.TemporaryDirectory(prefix="bcssn-replay-") as tmp:
        with serving(server_command(config, endpoint, Path(tmp))):
            command = [
                "world",
                "--connect",
                endpoint,
                "--replay",
                str(config.replay),
                "--scenes",
                config.scenes,
                "--no-progress",
                *_zenoh_config(config),
            ]
            if config.json_path:
                command += ["--json", str(config.json_path)]
            return subprocess.run(tied(cli_command(*command)), env=child_env()).returncode


@_server_start_failure_exits_2
def run_closed_loop(config: RunConfig, reference_planner: str | None, default_episodes: int) -> int:
    """Run the episodes; print the table; write the result to ``config.result_path``. Non-zero when episodes
    are missing."""
    from model.planners.registry import PlannerLoadError, find_planner

    if config.from_log is not None:
        from bcssn_sim.run.from_log import run_from_log

        return run_from_log(config)
    try:
        find_planner(config.server.planner)  # an unknown name fails here, not as a server that never starts
        target = episode_target(config, default_episodes)
        run = RunSettings(
            **config.model_dump(include=set(EPISODE_SETTINGS)),
            episodes_requested=target.episodes,
            miles_target=target.miles,
            worlds=config.world_count,
            world_processes=config.process_count,
        )
        earlier = _earlier_part(config)
        finished = [] if earlier is None else earlier.finished_prefix()
        if earlier is not None:
            earlier.check_same_episodes(run)
            _check_keeps_every_episode(finished, target)
    except (PlannerLoadError, ValueError) as exc:  # ResumeError is one
        print(f"bcssn-sim: {exc}", file=sys.stderr)
        return 2
    json_path = config.result_path
    label = config.label or (earlier.label if earlier else None)
    endpoint = config.listen or free_endpoint()
    started = time.perf_counter()
    checkpoint = None if config.server.checkpoint is None else str(config.server.checkpoint)
    resumed_at = [] if earlier is None else [*earlier.resumed_at, len(finished)]
    with tempfile.TemporaryDirectory(prefix="bcssn-run-") as tmp:
        stats_path = Path(tmp) / "server.json"
        # OMP_NUM_THREADS is torch's own knob (its inter-op pools), set for the child before torch loads
        server_env = child_env(OMP_NUM_THREADS=str(config.server_runtime().threads))
        with serving(server_command(config, endpoint, Path(tmp), reference_planner), server_env) as ready:
            planner = ready_line_planner(ready)  # the server's name for it (e.g. "bcssn+safety")
            # hashed once the server has loaded it: a missing file is the server's error, said in its own words
            digests = CheckpointDigests.of(config.server.checkpoint)
            if earlier is not None:
                try:
                    earlier.check_same_planner(planner, checkpoint, digests)
                except ResumeError as exc:
                    print(f"bcssn-sim: {exc}", file=sys.stderr)
                    return 2
            partial = (
                None
                if json_path is None
                else ProgressiveResult(
                    json_path,
                    lambda episodes: EvalResult.build(
                        planner,
                        run,
                        episodes,
                        label=label,
                        checkpoint=checkpoint,
                        checkpoint_sha256=digests.weights,
                        checkpoint_config_sha256=digests.config,
                        resumed_at=resumed_at,
                    ),
                    finished=finished,
                )
            )
            outcome = _run_worlds(config, target, endpoint, partial, finished)
        wall_s = time.perf_counter() - started
        stats = _server_stats(stats_path)
    result = EvalResult.build(
        stats.planner if stats else planner,
        run,
        outcome.episodes,
        label=label,
        checkpoint=checkpoint,
        checkpoint_sha256=digests.weights,
        checkpoint_config_sha256=digests.config,
        missing_episodes=outcome.missing,
        episodes_beyond_target=outcome.beyond_target,
        resumed_at=resumed_at,
        **_figures_of_every_part(
            earlier, stats, reference_planner, outcome.rerun, (_steps(outcome.episodes) - _steps(finished), wall_s)
        ),
    )
    print(format_table(result))
    print(extras_line(result))
    for error in outcome.errors:
        print(f"bcssn-sim: {error}", file=sys.stderr)
    if json_path:
        result.write(json_path)
        print(f"metrics written to {json_path}")
    if not outcome.target_met:
        print(
            f"bcssn-sim: the run is incomplete: episodes {outcome.missing} are missing"
            + ("" if target.miles is None else f"; {result.miles:.2f} of {target.miles} miles"),
            file=sys.stderr,
        )
        return 1
    return 0


def _earlier_part(config: RunConfig) -> EvalResult | None:
    """The result ``--resume`` names (None without it); a file that is not one is a ValueError in one line."""
    if config.resume is None:
        return None
    try:
        return EvalResult.read(config.resume)
    except (OSError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"--resume {config.resume}: not an eval result ({first})") from None


def _check_keeps_every_episode(finished: list[EpisodeMetrics], target: EpisodeTarget) -> None:
    """A resumed run whose target ends before the episodes it goes on from would rewrite the result without
    some of them: refused (no finished episode is dropped from a result file)."""
    if not finished:
        return
    if target.episodes is not None and target.episodes < len(finished):
        raise ValueError(
            f"--resume: the result already holds episodes 0 .. {len(finished) - 1}, more than --episodes "
            f"{target.episodes}; ask for at least {len(finished)}"
        )
    before_last = sum(m.miles for m in finished[:-1])
    if target.miles is not None and before_last >= target.miles:
        raise ValueError(
            f"--resume: the result's first {len(finished) - 1} episodes already cover {before_last:.2f} miles, "
            f"more than --miles {target.miles:g}; ask for more than {before_last:.2f}"
        )


def _steps(episodes: list[EpisodeMetrics]) -> int:
    return sum(e.steps for e in episodes)


def _figures_of_every_part(
    earlier: EvalResult | None,
    stats: "ServerStats | None",
    reference_planner: str | None,
    rerun: list[int],
    timing: tuple[int, float],
) -> dict[str, Any]:
    """The figures a result has beside its episodes, of this part of the run (its server's, its re-runs, its
    steps and wall time in ``timing``) and of the ``earlier`` part it went on from, as one (a stopped part wrote
    no server figures and no wall time)."""
    timed_steps, wall_s = timing
    batching = None if stats is None else Batching(batches=stats.batches, mean_batch_size=stats.mean_batch_size)
    displacement = (
        None
        if stats is None or reference_planner is None
        else DisplacementSummary(
            reference_planner=reference_planner,
            ade_m=stats.ade_m,
            fde_m=stats.fde_m,
            steps_compared=stats.steps_compared,
        )
    )
    checks = Counter(stats.safety_checks if stats else {})
    safety_layer = None if stats is None else stats.safety_layer
    if earlier is not None:
        batching = earlier.batching.and_then(batching) if earlier.batching else batching
        displacement = earlier.displacement.and_then(displacement) if earlier.displacement else displacement
        checks.update(earlier.interventions_by_check)
        safety_layer = earlier.safety_layer if safety_layer is None else safety_layer
        rerun = sorted({*rerun, *earlier.rerun_episodes})
        earlier_timing = earlier.timing()
        if earlier_timing is not None:
            timed_steps, wall_s = timed_steps + earlier_timing[0], wall_s + earlier_timing[1]
    return {
        "batching": batching,
        "displacement": displacement,
        "interventions_by_check": dict(checks),
        "safety_layer": safety_layer,
        "rerun_episodes": rerun,
        "wall_s": wall_s,
        "timed_steps": timed_steps,
    }


def _run_worlds(
    config: RunConfig,
    target: EpisodeTarget,
    endpoint: str,
    partial: ProgressiveResult | None,
    finished: list[EpisodeMetrics],
) -> DispatchOutcome:
    world_env = child_env(OMP_NUM_THREADS="1")
    processes = [
        subprocess.Popen(
            tied(world_command(config, endpoint, n, k)),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=world_env,
        )
        for k, n in enumerate(config.slots())
    ]
    total = target.episodes
    bar = tqdm(
        total=total if total is not None else target.miles,
        initial=len(finished) if total is not None else min(sum(m.miles for m in finished), target.miles or 0),
        unit="episode" if total else "mi",
        bar_format=None if total else "{l_bar}{bar}| {n:.2f}/{total:.2f} mi [{elapsed}]",
    )

    def progress(metrics: EpisodeMetrics) -> None:  # in miles: episodes beyond the target fill the bar, no more
        bar.update(1 if total is not None else min(metrics.miles, bar.total - bar.n))
        if partial is not None:
            partial.add(metrics)

    try:
        return Dispatcher(processes, config.slots(), target, progress, finished).run()
    finally:
        bar.close()
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait()


def _server_stats(path: Path) -> "ServerStats | None":
    from server.server import ServerStats

    return ServerStats.model_validate_json(path.read_text()) if path.exists() else None


def extras_line(result: EvalResult) -> str:
    """What the server adds to the worlds' table."""
    line = ""
    if result.batching is not None:
        line = (
            f"server: {result.batching.batches} planner calls, mean batch {result.batching.mean_batch_size:.2f} worlds"
        )
    d = result.displacement
    if d is not None and d.ade_m is not None:
        line += (
            f"; ADE {d.ade_m:.2f} m, FDE {d.fde_m:.2f} m against {d.reference_planner} over {d.steps_compared:,} steps"
        )
    if result.interventions_by_check:
        checks = ", ".join(f"{n} {check}" for check, n in sorted(result.interventions_by_check.items()))
        line += f"; safety layer replacements by check: {checks}"
    return line
