"""The mock world as a process: episodes over the scenario suite through ``bridge.WorldClient`` in
lockstep, exactly as Unity talks to the server; one or several worlds per process.

Several worlds in one process are threads, each with its own WorldClient (its own Zenoh session and world
id) and its own MockWorld; each blocks in ``WorldClient.step`` while the server plans, so the threads
overlap their waits. They take episode ids from one source (an in-process range, or the eval process over
stdin: ``bcssn_sim.run.dispatch``) and derive each episode's scenario and seed from its id alone.
"""

import logging
import queue
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from bcssn_sim.run.dispatch import EpisodeDone, EpisodeFailed, encode_message
from bridge.client import ServerUnavailable, WorldClient
from bridge.session import SharedSession
from model.evaluation.episodes import EpisodeMetrics
from unity_protocol.messages import EpisodeEnd, ServerInfo, WorldHello
from world.fallback import BrakeOnPlannerError
from world.loop import Act, run_episode
from world.recording import EpisodeRecorder
from world.scenarios import episode_spec
from world.sim import MockWorld

log = logging.getLogger(__name__)


def run_one_episode(
    client: WorldClient,
    world: MockWorld,
    episode_id: int,
    scenario: str,
    seed: int,
    recorder: EpisodeRecorder | None = None,
    act: Act | None = None,
) -> EpisodeMetrics:
    """Send the episode's map, step until done (with ``act``, default ``client.step``), report the episode's
    end. ``client`` must be connected."""
    world.reset(scenario, seed, episode_id)
    client.send_map(world.map_message(client.world_id))
    braked_before = act.braked.total() if isinstance(act, BrakeOnPlannerError) else 0
    metrics = run_episode(world, client.world_id, act or client.step, recorder)
    if isinstance(act, BrakeOnPlannerError):
        metrics = metrics.model_copy(update={"braked_steps": act.braked.total() - braked_before})
    client.end_episode(
        EpisodeEnd(
            world_id=client.world_id,
            episode_id=episode_id,
            scenario=scenario,
            seed=seed,
            steps=metrics.steps,
            miles=metrics.miles,
            collisions=metrics.collisions,
        )
    )
    return metrics


def run_episodes(
    client: WorldClient,
    world: MockWorld,
    schedule: list[tuple[str, int]],
    recorder: EpisodeRecorder | None = None,
    progress: bool = True,
) -> list[EpisodeMetrics]:
    """For each (scenario, seed) of ``schedule``, episode ids counting from 0, on one world."""
    results = []
    for episode_id, (scenario, seed) in enumerate(tqdm(schedule, unit="episode", disable=not progress)):
        results.append(run_one_episode(client, world, episode_id, scenario, seed, recorder))
    return results


Take = Callable[[], int | None]  # the next episode id to run; None: no more
Report = Callable[[EpisodeDone | EpisodeFailed], None]


@dataclass(frozen=True)
class ClientOptions:
    """How each world's WorldClient reaches the server: endpoints (None: the default, or the config file's),
    how long it retries without an answer before giving up, and a Zenoh config file."""

    connect: list[str] | None = None
    retry_deadline_s: float = 120.0
    zenoh_config: Path | None = None

    def client(self, hello: WorldHello, shared_session: SharedSession | None = None) -> WorldClient:
        return WorldClient(
            hello,
            connect=self.connect,
            reconnect_deadline_s=self.retry_deadline_s,
            zenoh_config=self.zenoh_config,
            shared_session=shared_session,
        )


def serve_worlds(
    hellos: list[WorldHello],
    options: ClientOptions,
    make_world: Callable[[], MockWorld],
    scenario: str,
    seed: int,
    take: Take,
    report: Report,
    recorder: EpisodeRecorder | None = None,
) -> list[ServerInfo]:
    """One thread per hello, all on one Zenoh session (each world's own keys, token and subscribers on it):
    connect its client, then run episodes from ``take`` until it says no more, telling ``report`` how each
    ended. An episode that raises is reported failed and its world goes on, except when the server stayed
    away past the retry deadline: then that world stops (the next episode would only wait as long again).
    Steps the server's planner failed are braked through (world.fallback). Returns the server's answer to
    each world that connected; raises if none could. ``recorder`` needs a
    single world (one zarr writer)."""
    if recorder is not None and len(hellos) != 1:
        raise ValueError("recording episodes as zarr needs exactly one world")
    infos: list[ServerInfo] = []
    refusals: list[str] = []

    def world_thread(hello: WorldHello, session: SharedSession) -> None:
        world = make_world()
        try:
            client = options.client(hello, session)
            infos.append(client.connect())
        except Exception as exc:  # this world cannot start; the others take its share of the episodes
            refusals.append(f"world {hello.world_id}: {type(exc).__name__}: {exc}")
            return
        act = BrakeOnPlannerError(client.step, hello.vehicle)
        with client:
            while (episode_id := take()) is not None:
                name, episode_seed = episode_spec(scenario, seed, episode_id)
                try:
                    metrics = run_one_episode(client, world, episode_id, name, episode_seed, recorder, act)
                except Exception as exc:  # the eval process re-runs it elsewhere or reports it missing
                    log.warning("world %s: episode %d failed: %s", hello.world_id, episode_id, exc)
                    report(
                        EpisodeFailed(
                            episode_id=episode_id,
                            error=f"{type(exc).__name__}: {exc}",
                            server_gone=isinstance(exc, ServerUnavailable),
                        )
                    )
                    if isinstance(exc, ServerUnavailable):
                        break
                    continue
                report(EpisodeDone(metrics=metrics))
        if act.braked:
            log.warning("world %s braked on %s planner errors", hello.world_id, dict(act.braked))

    with SharedSession(options.connect, options.zenoh_config) as session:
        threads = [
            threading.Thread(target=world_thread, args=(hello, session), name=hello.world_id) for hello in hellos
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    for refusal in refusals:
        log.error("%s", refusal)
    if not infos:
        raise ConnectionError(
            f"no world could connect to {options.connect or 'the server'}: {refusals[0] if refusals else 'no worlds'}"
        )
    return infos


def range_source(episodes: int) -> Take:
    """Ids 0 .. episodes - 1, each to the first world that asks."""
    ids: Iterator[int] = iter(range(episodes))
    lock = threading.Lock()

    def take() -> int | None:
        with lock:
            return next(ids, None)

    return take


def stdin_source() -> Take:
    """Ids the eval process writes on stdin, one per line; end of input: no more."""
    ids: queue.Queue[int | None] = queue.Queue()

    def read() -> None:
        try:
            for line in sys.stdin:
                if line.strip():
                    ids.put(int(line))
        except ValueError as exc:  # not an episode id: stop taking work rather than guess
            log.error("episode ids on stdin: %s; no more episodes", exc)
        ids.put(None)

    threading.Thread(target=read, name="episode-ids", daemon=True).start()

    def take() -> int | None:
        episode_id = ids.get()
        if episode_id is None:
            ids.put(None)  # the other worlds see the end too
        return episode_id

    return take


def stdout_report() -> Report:
    """Each outcome as one JSON line on stdout (the eval process reads them)."""
    lock = threading.Lock()

    def report(message: EpisodeDone | EpisodeFailed) -> None:
        with lock:
            sys.stdout.write(encode_message(message))
            sys.stdout.flush()

    return report


def collecting_report(progress: bool, total: int) -> tuple[Report, list[EpisodeMetrics], list[EpisodeFailed]]:
    """A report that keeps the outcomes in lists (and shows a progress bar)."""
    done: list[EpisodeMetrics] = []
    failed: list[EpisodeFailed] = []
    lock = threading.Lock()
    bar = tqdm(total=total, unit="episode", disable=not progress)

    def report(message: EpisodeDone | EpisodeFailed) -> None:
        with lock:
            if isinstance(message, EpisodeDone):
                done.append(message.metrics)
            else:
                failed.append(message)
            bar.update()

    return report, done, failed


def world_hellos(base_id: str, worlds: int, hello: WorldHello) -> list[WorldHello]:
    """One hello per world: ``base_id`` alone for one world, ``base_id-k`` for several."""
    if worlds < 1:
        raise ValueError(f"--worlds must be >= 1, got {worlds}")
    ids = [base_id] if worlds == 1 else [f"{base_id}-{k}" for k in range(worlds)]
    return [hello.model_copy(update={"world_id": world_id}) for world_id in ids]
