"""Closed-loop runs as separate processes: a server and mock-world processes talking over Zenoh on loopback.

``demo`` and ``eval`` share this: start ``bcssn-sim serve`` and ``--world-processes`` processes of
``bcssn-sim world`` (the worlds reach the server only through Zenoh, exactly as Unity would), hand out
episode ids to whichever world is free (``model.evaluation.dispatch``), stop the server, and write one
``EvalResult`` from the worlds' episode outcomes and the server's own figures (batching, ADE/FDE).
"""

import argparse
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

from bcssn_sim.run.dispatch import Dispatcher, DispatchOutcome, EpisodeTarget
from bcssn_sim.run.processes import ServerStartError, child_env, cli_command, serving
from bridge.endpoints import free_endpoint
from model.evaluation.displacement import DisplacementSummary
from model.evaluation.episodes import EpisodeMetrics
from model.evaluation.result import Batching, EvalResult, ProgressiveResult, ResumeError, RunSettings
from model.evaluation.table import format_table
from model.files import CheckpointDigests
from model.planners.base import PLANNER_DEVICE_ENV, PLANNER_MICRO_BATCH_ENV, PLANNER_THREADS_ENV
from server.children import tied
from server.settings import ready_line_planner

if TYPE_CHECKING:  # the server module (and Zenoh) is imported only once a run has ended
    from server.server import ServerStats

P = ParamSpec("P")


def default_worlds(cpus: int | None = None) -> int:
    """Two per core: a lockstep world waits while the server plans, so one per core leaves cores idle, and on
    the 2-core machine 4 worlds in one process stepped faster than 1 or 16 (bench/bench_eval.py)."""
    return min(64, 2 * (cpus or os.cpu_count() or 1))


def default_world_processes(worlds: int, cpus: int | None = None) -> int:
    """One process per two cores (threads of one process share its interpreter lock), at most one per world."""
    return max(1, min(worlds, (cpus or os.cpu_count() or 1) // 2))


def default_planner_threads(world_processes: int, cpus: int | None = None) -> int:
    """The cores the world processes leave (torch's default of all cores fights them and Zenoh's threads)."""
    return max(1, (cpus or os.cpu_count() or 1) - world_processes)


def server_command(
    args: argparse.Namespace, endpoint: str, stats_path: Path, reference_planner: str | None
) -> list[str]:
    command = [
        "serve",
        "--listen",
        endpoint,
        "--planner",
        args.planner,
        "--viewer",
        args.viewer,
        "--stats-json",
        str(stats_path),
        "--log-level",
        "WARNING",
    ]
    if args.checkpoint:
        command += ["--checkpoint", str(args.checkpoint)]
    if args.safety:
        command.append("--safety")
    if args.no_record:
        command.append("--no-record")
    elif args.record:
        command += ["--record", str(args.record)]
    if reference_planner:
        command += ["--reference-planner", reference_planner]
    return cli_command(*command, *_zenoh_config(args))


def world_command(args: argparse.Namespace, endpoint: str, worlds: int, process_index: int) -> list[str]:
    command = [
        "world",
        "--connect",
        endpoint,
        "--scenario",
        args.scenario,
        "--seed",
        str(args.seed),
        "--perception",
        args.perception,
        "--ego-model",
        args.ego_model,
        "--worlds",
        str(worlds),
        "--world-id",
        f"eval-{os.getpid()}-{process_index}",
        "--episodes-from-stdin",
        "--no-progress",
    ]
    if args.record_zarr:
        command += ["--record", str(args.record_zarr)]
    return cli_command(*command, *_zenoh_config(args))


def _zenoh_config(args: argparse.Namespace) -> list[str]:
    return [] if args.zenoh_config is None else ["--zenoh-config", str(args.zenoh_config)]


class RunConfig:
    """The validated shape of a run: worlds, processes, planner threads and the episode target."""

    def __init__(self, args: argparse.Namespace) -> None:
        """Each flag's own range is its argparse type's (bcssn_sim.cli.arguments); here what needs several."""
        from world.scenarios import episode_spec  # the suite (and numpy) once a run starts, not for --help

        episode_spec(args.scenario, args.seed, 0)  # an unknown scenario fails here, not in every world
        self.target = (
            EpisodeTarget(miles=args.miles) if args.miles is not None else EpisodeTarget(episodes=args.episodes)
        )
        one_world = args.record_zarr is not None
        self.worlds = args.worlds or (1 if one_world else default_worlds())
        self.world_processes = min(self.worlds, args.world_processes or default_world_processes(self.worlds))
        if one_world and self.worlds != 1:
            raise ValueError("--record-zarr writes one zarr from one world: use --worlds 1")
        self.planner_threads = args.planner_threads or default_planner_threads(self.world_processes)
        self.planner_micro_batch = args.planner_micro_batch
        self.planner_device = args.planner_device

    def planner_env(self) -> dict[str, str]:
        """The server's environment for its planner: threads, and the micro-batch and device where asked for."""
        env = {"OMP_NUM_THREADS": str(self.planner_threads), PLANNER_THREADS_ENV: str(self.planner_threads)}
        if self.planner_micro_batch is not None:
            env[PLANNER_MICRO_BATCH_ENV] = str(self.planner_micro_batch)
        if self.planner_device is not None:
            env[PLANNER_DEVICE_ENV] = self.planner_device
        return env

    def slots(self) -> list[int]:
        """Worlds per process, as even as possible."""
        base, extra = divmod(self.worlds, self.world_processes)
        return [base + (k < extra) for k in range(self.world_processes)]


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
def run_replay(args: argparse.Namespace) -> int:
    """``eval --replay``: a server and one replay world (``world --replay``) as two processes over Zenoh."""
    endpoint = args.listen or free_endpoint()
    with tempfile.TemporaryDirectory(prefix="bcssn-replay-") as tmp:
        with serving(server_command(args, endpoint, Path(tmp) / "server.json", None)):
            command = [
                "world",
                "--connect",
                endpoint,
                "--replay",
                str(args.replay),
                "--scenes",
                args.scenes,
                "--no-progress",
                *_zenoh_config(args),
            ]
            if args.json:
                command += ["--json", str(args.json)]
            return subprocess.run(tied(cli_command(*command)), env=child_env()).returncode


@_server_start_failure_exits_2
def run_closed_loop(args: argparse.Namespace, reference_planner: str | None) -> int:
    """Run the episodes; print the table; write ``args.json``. Non-zero when episodes are missing."""
    from model.planners.registry import PlannerLoadError, find_planner

    try:
        find_planner(args.planner)  # an unknown name fails here, not as a server that never starts
        config = RunConfig(args)
        run = RunSettings(
            scenario=args.scenario,
            seed=args.seed,
            episodes_requested=config.target.episodes,
            miles_target=config.target.miles,
            worlds=config.worlds,
            world_processes=config.world_processes,
            ego_model=args.ego_model,
            perception=args.perception,
        )
        earlier = _earlier_part(args)
        finished = [] if earlier is None else earlier.finished_prefix()
        if earlier is not None:
            earlier.check_same_episodes(run)
            _check_keeps_every_episode(finished, config.target)
    except (PlannerLoadError, ValueError) as exc:  # ResumeError is one
        print(f"bcssn-sim: {exc}", file=sys.stderr)
        return 2
    json_path = args.json or args.resume
    label = args.label or (earlier.label if earlier else None)
    endpoint = args.listen or free_endpoint()
    started = time.perf_counter()
    checkpoint = None if args.checkpoint is None else str(args.checkpoint)
    resumed_at = [] if earlier is None else [*earlier.resumed_at, len(finished)]
    with tempfile.TemporaryDirectory(prefix="bcssn-run-") as tmp:
        stats_path = Path(tmp) / "server.json"
        server_env = child_env(**config.planner_env())
        with serving(server_command(args, endpoint, stats_path, reference_planner), server_env) as ready:
            planner = ready_line_planner(ready)  # the server's name for it (e.g. "bcssn+safety")
            # hashed once the server has loaded it: a missing file is the server's error, said in its own words
            digests = CheckpointDigests.of(args.checkpoint)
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
            outcome = _run_worlds(args, config, endpoint, partial, finished)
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
            + ("" if config.target.miles is None else f"; {result.miles:.2f} of {config.target.miles} miles"),
            file=sys.stderr,
        )
        return 1
    return 0


def _earlier_part(args: argparse.Namespace) -> EvalResult | None:
    """The result ``--resume`` names (None without it); a file that is not one is a ValueError in one line."""
    if args.resume is None:
        return None
    if args.json is not None and args.json != args.resume:
        raise ValueError("--resume writes the result it goes on from: leave out --json, or give it the same path")
    try:
        return EvalResult.read(args.resume)
    except (OSError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"--resume {args.resume}: not an eval result ({first})") from None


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
    args: argparse.Namespace,
    config: RunConfig,
    endpoint: str,
    partial: ProgressiveResult | None,
    finished: list[EpisodeMetrics],
) -> DispatchOutcome:
    world_env = child_env(OMP_NUM_THREADS="1")
    processes = [
        subprocess.Popen(
            tied(world_command(args, endpoint, n, k)),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=world_env,
        )
        for k, n in enumerate(config.slots())
    ]
    total = config.target.episodes
    bar = tqdm(
        total=total if total is not None else config.target.miles,
        initial=len(finished) if total is not None else min(sum(m.miles for m in finished), config.target.miles or 0),
        unit="episode" if total else "mi",
        bar_format=None if total else "{l_bar}{bar}| {n:.2f}/{total:.2f} mi [{elapsed}]",
    )

    def progress(metrics: EpisodeMetrics) -> None:  # in miles: episodes beyond the target fill the bar, no more
        bar.update(1 if total is not None else min(metrics.miles, bar.total - bar.n))
        if partial is not None:
            partial.add(metrics)

    try:
        return Dispatcher(processes, config.slots(), config.target, progress, finished).run()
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
