"""The mock world as a process: episodes over the scenario suite through ``bridge.WorldClient`` in
lockstep, exactly as Unity talks to the server; one or several worlds per process.

Two ways to run several worlds in one process, both taking episode ids from one source (an in-process range, or
the eval process over stdin: ``bcssn_sim.run.dispatch``) and deriving each episode's scenario and seed from its id
alone, so that an episode's outcome does not depend on which world ran it, or how:

- ``serve_pool`` (the default for privileged perception without a zarr recording): all the process's worlds are
  one pool (``world.pool.WorldPool``: their traffic and egos stepped as arrays), stepped by one thread: the
  observations of every world with an episode under way go to the server as one ObservationBatch (protocol 1.4,
  ``bridge.pool_client``), the actions come back as one reply, and are applied in one ``WorldPool.apply``. Each
  world keeps its own WorldClient (hello naming the pool, token, maps, episode ends).
- ``serve_worlds``: one thread per world, each with its own WorldClient and MockWorld; each blocks in
  ``WorldClient.step`` while the server plans, so the threads overlap their waits (camera perception, zarr
  recording, or ``--no-pool``).
"""

import bisect
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bcssn_sim.run.dispatch import EpisodeDone, EpisodeFailed, encode_message
from bridge.client import ServerUnavailable, WorldClient
from bridge.pool_client import AgentColumns, PoolClient, connect_all, observation_batch
from bridge.session import SharedSession
from model.evaluation.episodes import EpisodeMetrics
from model.scene import AGENT_CLASSES, RoadMap
from unity_protocol.messages import (
    AGENT_COLUMNS,
    AGENT_LABEL_CODES,
    Action,
    AgentLabel,
    EgoState,
    EpisodeEnd,
    Observation,
    ObservationBatch,
    ServerInfo,
    WorldHello,
)
from world.fallback import BrakeOnPlannerError
from world.loop import Act, EpisodeSteps, run_episode
from world.pool import ObservationArrays, WorldPool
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
    return _end_episode(client, metrics, episode_id, scenario, seed, act, braked_before)


def _end_episode(
    client: WorldClient,
    metrics: EpisodeMetrics,
    episode_id: int,
    scenario: str,
    seed: int,
    act: object,
    braked_before: int,
) -> EpisodeMetrics:
    """Tell the server the episode's end; the metrics with the steps braked through since ``braked_before``."""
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
        _tell_braked(hello.world_id, act)

    with SharedSession(options.connect, options.zenoh_config) as session:
        threads = [
            threading.Thread(target=world_thread, args=(hello, session), name=hello.world_id) for hello in hellos
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    return _connected(infos, refusals, options)


def _connected(infos: list[ServerInfo], refusals: list[str], options: ClientOptions) -> list[ServerInfo]:
    """The server's answers to the worlds that connected, the others logged; ConnectionError when none did."""
    for refusal in refusals:
        log.error("%s", refusal)
    if not infos:
        raise ConnectionError(
            f"no world could connect to {options.connect or 'the server'}: {refusals[0] if refusals else 'no worlds'}"
        )
    return infos


@dataclass
class _SlotView:
    """One slot of a pool as the world ``EpisodeSteps`` reads (world.loop.SteppedWorld); the pool applies."""

    pool: WorldPool
    slot: int

    @property
    def done(self) -> bool:
        return self.pool.done(self.slot)

    def observation(self, world_id: str) -> Observation:
        return self.pool.observation(self.slot, world_id)

    def apply(self, action: Action) -> None:
        self.pool.apply({self.slot: action})

    @property
    def episode_metrics(self) -> EpisodeMetrics:
        return self.pool.episode_metrics(self.slot)

    @property
    def road_map(self) -> RoadMap:
        return self.pool.road_map(self.slot)


@dataclass
class _Episode:
    episode_id: int
    scenario: str
    seed: int
    steps: EpisodeSteps
    braked_before: int


@dataclass
class _Member:
    """A world of the pool: its client, its braking fallback, and its episode under way (None: idle)."""

    slot: int
    client: WorldClient
    act: BrakeOnPlannerError
    episode: _Episode | None = None
    stopped: bool = False


def serve_pool(
    hellos: list[WorldHello],
    options: ClientOptions,
    pool: WorldPool,
    scenario: str,
    seed: int,
    take: Take,
    report: Report,
) -> list[ServerInfo]:
    """The process's worlds as one pool (``hellos[k]`` is slot k's world; their ``pool_id`` names the pool), on
    one Zenoh session and one stepping thread: connect every world, then until ``take`` has no more episodes,
    start an episode on each idle world, send the observations of every world with an episode under way as one
    batch, apply the answers, and end the episodes that are done. Outcomes and failures are reported as by
    ``serve_worlds``; a world whose server stayed away past the retry deadline stops."""
    pool_ids = {hello.pool_id for hello in hellos}
    if len(pool_ids) != 1 or None in pool_ids:
        raise ValueError(f"a pool's hellos name one pool, got {sorted(map(str, pool_ids))}")
    with SharedSession(options.connect, options.zenoh_config) as session:
        members, infos, refusals = _connect(hellos, options, session)
        if members:
            pool_client = PoolClient(str(hellos[0].pool_id), [m.client for m in members])
            ids = _IdFeed(take)
            try:
                _step_pool(pool, pool_client, members, scenario, seed, ids, report)
            finally:
                for member in members:
                    member.client.close()
                    _tell_braked(member.client.world_id, member.act)
    return _connected(infos, refusals, options)


def _tell_braked(world_id: str, act: Act) -> None:
    """One line per world that braked through planner failures (the steps are not the planner's)."""
    if isinstance(act, BrakeOnPlannerError) and act.braked:
        log.warning("world %s braked on %s planner errors", world_id, dict(act.braked))


def _connect(
    hellos: list[WorldHello], options: ClientOptions, session: SharedSession
) -> tuple[list[_Member], list[ServerInfo], list[str]]:
    """Every world's client connected (``bridge.pool_client.connect_all``); the ones that could not, as lines."""
    clients = [options.client(hello, session) for hello in hellos]
    members, infos, refusals = [], [], []
    for slot, (client, result) in enumerate(zip(clients, connect_all(clients), strict=True)):
        if isinstance(result, ServerInfo):
            members.append(_Member(slot, client, BrakeOnPlannerError(client.step, client.hello.vehicle)))
            infos.append(result)
        else:  # this world cannot start; the others take its share of the episodes
            refusals.append(f"world {client.world_id}: {type(result).__name__}: {result}")
    return members, infos, refusals


def _step_pool(
    pool: WorldPool,
    pool_client: PoolClient,
    members: list[_Member],
    scenario: str,
    seed: int,
    ids: "_IdFeed",
    report: Report,
) -> None:
    while True:
        idle = [m for m in members if m.episode is None and not m.stopped]
        ids.ask(len(idle))
        for member in idle:
            _start(pool, member, scenario, seed, ids, report)
        running = [(i, m) for i, m in enumerate(members) if m.episode is not None]
        if not running:
            if ids.ended or all(m.stopped for m in members):
                return
            ids.wait()
            continue
        observations, columns = _observe(pool, running)
        started = time.perf_counter()
        try:
            answers = pool_client.step_with(
                list(observations),
                partial(_batch_of, pool_client.pool_id, observations, columns),
                lambda index: pool.observation(members[index].slot, members[index].client.world_id),
            )
        except ServerUnavailable as exc:
            for index in observations:
                _fail(pool, members[index], exc, report)
            continue
        latency_ms = 1000.0 * (time.perf_counter() - started)
        actions: dict[int, Action] = {}
        for index, answer in answers.items():
            member = members[index]
            try:
                action = member.act.answer(observations[index], answer)
            except Exception as exc:
                _fail(pool, member, exc, report)
                continue
            assert member.episode is not None
            member.episode.steps.acted(action, latency_ms)
            actions[member.slot] = action
        pool.apply(actions)
        for member in members:
            if member.episode is not None and member.slot in actions:
                member.episode.steps.applied()
                if pool.done(member.slot):
                    _finish(pool, member, report)


def _observe(pool: WorldPool, running: list[tuple[int, _Member]]) -> tuple[dict[int, Observation], AgentColumns]:
    """The running (index, member) pairs' observations, without agent objects (their agents go to the episodes'
    traces as rows, and to the batch as the returned columns), made from the pool's arrays at once."""
    arrays = pool.observation_arrays([m.slot for _, m in running])
    made = pool_observations(arrays, [m.client.world_id for _, m in running])
    columns = agent_columns_of(arrays)
    rows = np.column_stack([columns.boxes, arrays.agents_track_id])
    names = _CLASS_NAMES[arrays.agents_class].tolist()
    bounds = arrays.agent_offsets.tolist()
    observations = {}
    for k, ((index, member), observation) in enumerate(zip(running, made, strict=True)):
        assert member.episode is not None
        agents = slice(bounds[k], bounds[k + 1])
        observations[index] = member.episode.steps.observed_rows(observation, rows[agents], names[agents])
    return observations, columns


_CLASS_NAMES = np.array(AGENT_CLASSES)
_CODE_OF_CLASS = np.array([AGENT_LABEL_CODES.index(AgentLabel(name)) for name in AGENT_CLASSES], dtype=np.uint8)


def _batch_of(
    pool_id: str, observations: dict[int, Observation], columns: AgentColumns, indices: list[int]
) -> ObservationBatch:
    """The batch of ``indices`` (the pool's worlds served by one server): all of them in the usual case."""
    order = list(observations)
    if indices == order:
        return observation_batch(pool_id, [observations[i] for i in indices], columns)
    starts = np.cumsum([0, *columns.counts]).tolist()
    spans = {index: range(starts[k], starts[k + 1]) for k, index in enumerate(order)}
    rows = np.array([row for index in indices for row in spans[index]], dtype=np.int64)
    subset = AgentColumns(
        columns.boxes[rows], columns.track_ids[rows], columns.labels[rows], [len(spans[i]) for i in indices]
    )
    return observation_batch(pool_id, [observations[i] for i in indices], subset)


def agent_columns_of(arrays: ObservationArrays) -> AgentColumns:
    """The slots' agents as an ObservationBatch's columns, straight from the pool's arrays."""
    boxes = np.column_stack(
        [arrays.agents_xy_m, arrays.agents_yaw_rad, arrays.agents_extent_m, arrays.agents_velocity_mps]
    )
    return AgentColumns(
        boxes=boxes.astype(np.float64).reshape(-1, len(AGENT_COLUMNS)),
        track_ids=arrays.agents_track_id.astype(np.int32),
        labels=_CODE_OF_CLASS[arrays.agents_class],
        counts=np.diff(arrays.agent_offsets).tolist(),
    )


def pool_observations(arrays: ObservationArrays, world_ids: list[str]) -> list[Observation]:
    """What ``WorldPool.observation`` gives for each slot of ``arrays``, the same fields and numbers but **no
    agents** (``agents`` is empty: a pooled world's agents travel as arrays; a pydantic object per agent was most of
    a pooled world's step). Tests compare them with ``WorldPool.observation``."""
    egos = zip(
        arrays.ego_xy_m.tolist(),
        arrays.ego_yaw_rad.tolist(),
        arrays.ego_extent_m.tolist(),
        arrays.ego_velocity_mps.tolist(),
        arrays.ego_yaw_rate_radps.tolist(),
        arrays.ego_steering_rad.tolist(),
        strict=True,
    )
    return [
        Observation(
            world_id=world_id,
            episode_id=episode_id,
            step=step,
            sim_time_s=sim_time_s,
            ego=EgoState(
                x_m=x,
                y_m=y,
                yaw_rad=yaw,
                vx_mps=vx,
                vy_mps=vy,
                yaw_rate_radps=yaw_rate,
                steering_rad=steering,
                length_m=length,
                width_m=width,
            ),
            environment=environment,
            collisions=list(collisions),
        )
        for world_id, episode_id, step, sim_time_s, (
            (x, y),
            yaw,
            (length, width),
            (vx, vy),
            yaw_rate,
            steering,
        ), environment, collisions in zip(
            world_ids,
            arrays.episode_id.tolist(),
            arrays.step.tolist(),
            arrays.sim_time_s.tolist(),
            egos,
            arrays.environment,
            arrays.collisions,
            strict=True,
        )
    ]


def _start(pool: WorldPool, member: _Member, scenario: str, seed: int, ids: "_IdFeed", report: Report) -> None:
    """Give an idle world its next episode, if an id is there (none yet: it asks and stays idle this step)."""
    episode_id = ids.poll()
    if episode_id is None:
        member.stopped = ids.ended
        return
    name, episode_seed = episode_spec(scenario, seed, episode_id)
    client, slot = member.client, member.slot
    steps = EpisodeSteps(_SlotView(pool, slot), client.world_id)
    member.episode = _Episode(episode_id, name, episode_seed, steps, member.act.braked.total())
    try:
        pool.reset(slot, name, episode_seed, episode_id)
        client.send_map(pool.map_message(slot, client.world_id))
    except Exception as exc:
        _fail(pool, member, exc, report)


def _finish(pool: WorldPool, member: _Member, report: Report) -> None:
    episode = member.episode
    assert episode is not None
    member.episode = None
    try:
        metrics = _end_episode(
            member.client,
            episode.steps.finish(),
            episode.episode_id,
            episode.scenario,
            episode.seed,
            member.act,
            episode.braked_before,
        )
    except Exception as exc:
        member.episode = episode
        _fail(pool, member, exc, report)
        return
    finally:
        pool.release(member.slot)
    report(EpisodeDone(metrics=metrics))


def _fail(pool: WorldPool, member: _Member, exc: BaseException, report: Report) -> None:
    """The member's episode failed: reported (the eval process re-runs it elsewhere or reports it missing)."""
    episode = member.episode
    assert episode is not None
    member.episode = None
    pool.release(member.slot)
    log.warning("world %s: episode %d failed: %s", member.client.world_id, episode.episode_id, exc)
    gone = isinstance(exc, ServerUnavailable)
    report(EpisodeFailed(episode_id=episode.episode_id, error=f"{type(exc).__name__}: {exc}", server_gone=gone))
    member.stopped = member.stopped or gone


class _IdFeed:
    """Episode ids from ``take`` without blocking the pool's thread: a source that blocks (the eval process's,
    which hands out the next id only once an outcome came back) is read by a thread of its own, one id per ask."""

    def __init__(self, take: Take) -> None:
        self._ids: queue.Queue[int | None] = queue.Queue()
        self._asks = threading.Semaphore(0)
        self._asked = 0  # ids asked for and not yet polled
        self._waited: list[int | None] = []  # what ``wait`` took off the queue, polled first
        self.ended = False
        threading.Thread(target=self._read, args=(take,), name="pool-episode-ids", daemon=True).start()

    def _read(self, take: Take) -> None:
        while True:
            self._asks.acquire()
            episode_id = take()
            self._ids.put(episode_id)
            if episode_id is None:
                return

    def ask(self, wanted: int) -> None:
        """Have ``wanted`` ids asked for (the idle worlds' count)."""
        while not self.ended and self._asked < wanted:
            self._asked += 1
            self._asks.release()

    def poll(self) -> int | None:
        """The next id if one is there; else None (``ended`` tells whether none will come)."""
        if self.ended:
            return None
        if self._waited:
            episode_id = self._waited.pop()
        else:
            try:
                episode_id = self._ids.get_nowait()
            except queue.Empty:
                return None
        self._asked -= 1
        self.ended = episode_id is None
        return episode_id

    def wait(self) -> None:
        """Until an id (or the end) is there to be polled."""
        if self.ended or self._waited:
            return
        self.ask(1)
        self._waited.append(self._ids.get())  # not put back in the queue: behind the end it would be lost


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
    """A report that keeps the outcomes in lists, the finished episodes in id order whichever world finished first
    (a pool's worlds finish in step order), and shows a progress bar."""
    done: list[EpisodeMetrics] = []
    failed: list[EpisodeFailed] = []
    lock = threading.Lock()
    bar = tqdm(total=total, unit="episode", disable=not progress)

    def report(message: EpisodeDone | EpisodeFailed) -> None:
        with lock:
            if isinstance(message, EpisodeDone):
                bisect.insort(done, message.metrics, key=lambda metrics: metrics.episode_id)
            else:
                failed.append(message)
            bar.update()

    return report, done, failed


def world_hellos(base_id: str, worlds: int, hello: WorldHello, pool: bool = False) -> list[WorldHello]:
    """One hello per world: ``base_id`` alone for one world, ``base_id-k`` for several; ``pool``: each names the
    pool ``base_id-pool`` (see ``serve_pool``)."""
    if worlds < 1:
        raise ValueError(f"--worlds must be >= 1, got {worlds}")
    ids = [base_id] if worlds == 1 else [f"{base_id}-{k}" for k in range(worlds)]
    pool_id = f"{base_id}-pool" if pool else None
    return [hello.model_copy(update={"world_id": world_id, "pool_id": pool_id}) for world_id in ids]
