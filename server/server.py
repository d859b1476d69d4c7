"""The bcssn-sim server: one Zenoh session, any number of worlds, one planning loop.

Zenoh callbacks only enqueue (no Zenoh calls, no planning inside a callback); a single loop thread
owns all world state, drains what has arrived, answers hellos/maps/episode ends, and plans every
pending step of every world in one batch.

Faults stay where they start: bad input is answered with a typed ErrorMessage on the world's error key
(and as the query's reply) and logged as one short line; a failure while handling one event or one
world's step is refused for that world alone. If the loop itself cannot go on, ``failure`` is set and
``wait()`` returns, so that the process exits non-zero instead of living on deaf.
"""

import logging
import os
import queue
import socket
import threading
import time
import uuid
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh
from pydantic import BaseModel

from bridge.convert import road_map_from_message
from bridge.session import open_session
from model.planners.base import Planner, planner_raster_config
from model.raster import rasterize
from model.scene import RoadMap
from server.outbox import Outbox
from server.pipeline import PlannerError, PlanningPipeline, StepRequest, StepResult, has_safety_layer
from server.settings import ServerSettings
from server.worlds import WorldRegistry, WorldState
from unity_protocol import keys
from unity_protocol.codec import decode, encode, map_content_hash, peek_header
from unity_protocol.errors import ErrorCode, ProtocolError, bounded
from unity_protocol.messages import (
    MAX_INT32,
    EpisodeEnd,
    ErrorMessage,
    MapMessage,
    Message,
    Observation,
    ServerInfo,
    WorldHello,
)

if TYPE_CHECKING:  # rerun is imported only when a session is recorded
    from server.recording import SessionRecorder
    from server.wirelog import WireLogWriter

log = logging.getLogger(__name__)

CAPABILITIES = ["lockstep", "streaming", "camera-perception", "batched-planning", "server-scoped-keys", "map-reuse"]
SWEEP_INTERVAL_S = 1.0
_EXPECTED = {
    "hello": WorldHello,
    "step": Observation,
    "observation": Observation,
    "map": MapMessage,
    "episode": EpisodeEnd,
}


@dataclass
class _Event:
    """Something a Zenoh callback saw. ``query`` is set for requests that expect a reply."""

    kind: str  # info | hello | step | map | episode | observation | alive | gone
    key: str
    payload: bytes | None = None
    query: Any = None


@dataclass
class _PendingStep:
    """A step to plan, with everything it needs taken when it arrived: a hello or a vanished token in the
    same batch replaces or frees the world's state, and must not change what this step is planned with."""

    world_id: str
    observation: Observation
    query: Any  # None for streaming observations: the action is put on the action key
    key: str
    state: WorldState
    road_map: RoadMap


class ServerStats(BaseModel):
    server_id: str
    planner: str
    batches: int
    mean_batch_size: float
    ade_m: float | None  # None: no reference planner compared
    fde_m: float | None
    steps_compared: int
    steps_by_world: dict[str, int]
    refusals_by_code: dict[str, int]
    safety_layer: bool = False  # the planner's plans pass through a safety layer
    safety_checks: dict[str, int] = {}  # plans the safety layer replaced, by what acted (a plan may count twice)

    def write(self, path: Path) -> None:
        path.write_text(self.model_dump_json(indent=2))


class _RefusalLog:
    """One short line per (world, code) per second, with a count of what it did not print: a client's errors
    are the client's, and a flood of them must not become a flood of log."""

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self._last: dict[tuple[str, str], tuple[float, int]] = {}

    def __call__(self, world_id: str, error: ProtocolError, leaf: str) -> None:
        key = (world_id, error.code.value)
        now = time.monotonic()
        last, suppressed = self._last.get(key, (-float("inf"), 0))
        if now - last < self.interval_s:
            self._last[key] = (last, suppressed + 1)
            return
        if len(self._last) > 10_000:  # world ids are the sender's choice: bound the table too
            self._last.clear()
        self._last[key] = (now, 0)
        more = f" (+{suppressed} more like it)" if suppressed else ""
        log.warning("refused %s from world %s: %s%s", leaf, world_id, error, more)


class Server:
    """Use as a context manager, or ``start()`` / ``stop()``; ``wait()`` blocks until stopped."""

    def __init__(
        self,
        settings: ServerSettings,
        planner: Planner,
        recorder: "SessionRecorder | None" = None,
        reference_planner: Planner | None = None,
        wire_log: "WireLogWriter | None" = None,
    ) -> None:
        self.settings = settings
        self.wire_log = wire_log  # its calls only queue: its own thread writes (server.wirelog)
        self.server_id = settings.server_id or default_server_id()
        keys.validate_server_id(self.server_id)
        self.planner = planner
        self.recorder = recorder  # its calls only queue: its own worker thread logs, off the planning loop
        self.pipeline = PlanningPipeline(planner, reference=reference_planner, budget_ms=settings.planner_budget_ms)
        self.worlds = WorldRegistry(idle_timeout_s=settings.idle_timeout_s)
        self.batch_sizes: deque[int] = deque(maxlen=10_000)  # the latest batches; totals below cover them all
        self._batches, self._planned = 0, 0
        self._displacement_sums_m, self._steps_compared = np.zeros(2), 0
        self._safety_checks: Counter[str] = Counter()
        self.refusals: dict[str, int] = {}
        self.failure: BaseException | None = None
        self._refusal_log = _RefusalLog()
        self._events: queue.Queue[_Event] = queue.Queue()
        self._stop = threading.Event()
        self._stop_asked = False  # set by request_stop: a plain flag, so that a signal handler takes no lock
        self._session: zenoh.Session | None = None
        self._outbox: Outbox | None = None  # replies and puts leave through it, off the loop thread
        self._entities: list[Any] = []
        self._thread: threading.Thread | None = None
        self._next_sweep_s = 0.0

    # lifecycle -----------------------------------------------------------------------------------
    def start(self) -> "Server":
        s = self.settings
        listen = s.listen_endpoints
        self._session = open_session(s.zenoh_mode, listen=listen, connect=s.connect or None, config_file=s.zenoh_config)
        self._outbox = Outbox(self._session)
        try:
            self._entities = self._declare(self._session)
        except BaseException:  # __exit__ never runs when __enter__ fails: close the session here
            self.stop()
            raise
        self._thread = threading.Thread(target=self._loop, name="bcssn-server-loop", daemon=True)
        self._thread.start()
        log.info(
            "server %s listening on %s (mode %s), planner %s, unscoped keys %s",
            self.server_id,
            listen or "-",
            s.zenoh_mode,
            self.planner.name,
            "served" if self.serves_unscoped else "not served",
        )
        return self

    @property
    def serves_unscoped(self) -> bool:
        """The 1.0 keys (hello on server/info, world/{id}/step) belong to one server of a mesh: the router."""
        if self.settings.serve_unscoped is not None:
            return self.settings.serve_unscoped
        return not self.settings.connect

    def _declare(self, session: zenoh.Session) -> list[Any]:
        queries = {keys.server_info(self.server_id): "info"}
        puts: dict[str, str] = {}
        for scope in [self.server_id, *([None] if self.serves_unscoped else [])]:
            queries.update({keys.all_worlds(leaf, scope): leaf for leaf in ("hello", "map", "step", "episode")})
            puts.update({keys.all_worlds(leaf, scope): leaf for leaf in ("map", "observation")})
        if self.serves_unscoped:
            queries[keys.SERVER_INFO] = "info"
        return [
            *(session.declare_queryable(key, self._enqueue_query(kind)) for key, kind in queries.items()),
            *(session.declare_subscriber(key, self._enqueue_sample(kind)) for key, kind in puts.items()),
            session.liveliness().declare_subscriber(keys.ALL_WORLDS_ALIVE, self._on_liveliness, history=True),
            session.liveliness().declare_token(keys.server_alive(self.server_id)),
        ]

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        if self._outbox is not None:  # after the loop: what it answered still goes out, before the session closes
            self._outbox.close()
        for entity in self._entities:
            entity.undeclare()
        self._entities = []
        if self._session is not None:
            self._session.close()
            self._session = None
        if self.recorder is not None:
            self.recorder.close()
        if self.wire_log is not None:
            self.wire_log.close()

    def wait(self) -> None:
        """Until the loop stops or a stop is asked (``request_stop``, read at least every 0.2 s)."""
        while not (self._stop_asked or self._stop.wait(0.2)):
            pass

    def request_stop(self) -> None:
        """Safe from a signal handler: ``wait()`` returns, and leaving the ``with`` block stops the loop.

        It sets a flag and takes no lock. ``Event.set`` would take the Event's lock, which the thread that the
        handler interrupts may hold inside ``Event.wait``: the handler then waits for its own thread, forever (a
        server that outlived its SIGINT, seen under load).
        """
        self._stop_asked = True

    def __enter__(self) -> "Server":
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def stats(self) -> "ServerStats":
        """Figures only the server sees: batching, the worlds it served, refusals, and ADE/FDE when a reference
        planner runs (None when nothing was compared: NaN would not survive its own JSON)."""
        compared = self._steps_compared
        ade, fde = (float(v) for v in self._displacement_sums_m / compared) if compared else (None, None)
        return ServerStats(
            server_id=self.server_id,
            planner=self.planner.name,
            batches=self._batches,
            mean_batch_size=self._planned / self._batches if self._batches else 0.0,
            ade_m=ade,
            fde_m=fde,
            steps_compared=compared,
            steps_by_world=dict(self.worlds.served),
            refusals_by_code=dict(self.refusals),
            safety_layer=has_safety_layer(self.planner),
            safety_checks=dict(self._safety_checks),
        )

    def info(self) -> ServerInfo:
        return ServerInfo(
            server_id=self.server_id,
            planner=bounded(self.planner.name, 256),
            capabilities=CAPABILITIES,
            max_message_bytes=self.settings.max_message_bytes,
            worlds=len(self.worlds),
        )

    # Zenoh callbacks: enqueue only ----------------------------------------------------------------
    def _enqueue_query(self, kind: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else None
            self._events.put(_Event(kind, str(query.key_expr), payload, query))

        return on_query

    def _enqueue_sample(self, kind: str) -> Callable[[zenoh.Sample], None]:
        return lambda sample: self._events.put(_Event(kind, str(sample.key_expr), sample.payload.to_bytes()))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        kind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self._events.put(_Event(kind, str(sample.key_expr)))

    # the loop --------------------------------------------------------------------------------------
    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                self._sweep()
                try:
                    events = [self._events.get(timeout=0.1)]
                except queue.Empty:
                    continue
                if self.settings.batch_window_ms > 0:
                    time.sleep(self.settings.batch_window_ms / 1e3)
                while True:
                    try:
                        events.append(self._events.get_nowait())
                    except queue.Empty:
                        break
                self._handle(events)
        except BaseException as exc:  # every known fault is handled per event; this is a bug in the loop itself
            log.critical("the planning loop failed; the server stops (exit non-zero)", exc_info=True)
            self.failure = exc
            self._stop.set()

    def _sweep(self) -> None:
        now = time.monotonic()
        if now < self._next_sweep_s:
            return
        self._next_sweep_s = now + SWEEP_INTERVAL_S
        for world_id in self.worlds.forget_idle(now):
            log.info(
                "world %s sent nothing for %.0f s and holds no liveliness token; its state is freed",
                world_id,
                self.settings.idle_timeout_s,
            )

    def _handle(self, events: list[_Event]) -> None:
        steps: dict[str, list[_PendingStep]] = {}
        for event in events:
            try:
                pending = self._dispatch(event)
            except ProtocolError as exc:
                self._refuse(event, exc)
                continue
            except Exception as exc:  # a bug must not stop the other worlds; the world is told
                log.exception("internal error on %s", bounded(event.key, 160))
                self._refuse(event, ProtocolError(ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}"))
                continue
            if pending is not None:
                queued = steps.setdefault(pending.world_id, [])
                if pending.query is None:  # streaming: the latest observation of a world wins
                    queued[:] = [p for p in queued if p.query is not None]
                queued.append(pending)
        self._plan([p for queued in steps.values() for p in queued])

    def _dispatch(self, event: _Event) -> _PendingStep | None:
        if event.kind in ("alive", "gone"):
            self._on_presence(event)
            return None
        if event.kind == "info":
            self._on_info(event)
            return None
        world_id = _world_id(event.key)
        message = self._decode(event.payload)
        expected = _EXPECTED[event.kind]
        if not isinstance(message, expected):
            raise ProtocolError(
                ErrorCode.MALFORMED, f"expected {expected.__name__} on {event.kind}, got {message.kind}", field="type"
            )
        if message.world_id != world_id:
            raise ProtocolError(
                ErrorCode.INVALID,
                f"message for world {message.world_id!r} sent on the key of {world_id!r}",
                field="world_id",
            )
        if isinstance(message, WorldHello):
            self._hello(message, event)
            return None
        state = self.worlds.touch(world_id)
        if state is None:
            raise ProtocolError(
                ErrorCode.UNKNOWN_WORLD,
                f"world {world_id!r} has not said hello (query "
                f"{keys.hello(world_id, self.server_id)} with a WorldHello first)",
            )
        if self.wire_log is not None and event.payload is not None:
            self.wire_log.record(world_id, message, event.payload)
        if isinstance(message, MapMessage):
            state.start_episode(message.episode_id, self._episode_map(state, message))
            if self.recorder is not None:
                self.recorder.log_episode_start(
                    world_id,
                    message.episode_id,
                    message.scenario or "unknown",
                    message.seed if message.seed is not None else -1,
                    self.planner.name,
                )
            self._ack(event)
        elif isinstance(message, EpisodeEnd):
            if self.recorder is not None:
                self.recorder.log_episode_end(world_id, message, self.planner.name)
            self._ack(event)
        else:
            road_map = state.road_maps.get(message.episode_id)
            if road_map is None:
                raise ProtocolError(
                    ErrorCode.NO_MAP,
                    f"no map for episode {message.episode_id}: send the episode's "
                    f"MapMessage on {keys.map_(world_id, self.server_id)} first",
                    field="episode_id",
                )
            return _PendingStep(world_id, message, event.query, event.key, state, road_map)
        return None

    def _episode_map(self, state: WorldState, message: MapMessage) -> RoadMap:
        """The episode's map: the one this world sent under ``same_map_as``, or the message's own. A map with a
        ``map_hash`` is verified once and shared by every world that sends it: one RoadMap object, so what is
        cached per map (the raster's layer) is drawn once for all of them."""
        if message.same_map_as is not None:
            return state.map_by_hash(message.same_map_as)
        if message.map_hash is None:
            return road_map_from_message(message)
        road_map = self.worlds.shared_map(message.map_hash, lambda: _verified_map(message))
        state.keep_map(message.map_hash, road_map)
        return road_map

    def _on_info(self, event: _Event) -> None:
        if event.payload:  # the 1.0 handshake: a hello on server/info
            hello = self._decode(event.payload)
            if not isinstance(hello, WorldHello):
                raise ProtocolError(
                    ErrorCode.MALFORMED,
                    f"{keys.SERVER_INFO} takes a WorldHello payload, got {hello.kind}",
                    field="type",
                )
            self._hello(hello, event)
        else:
            self._reply(event.query, event.key, encode(self.info()))

    def _hello(self, hello: WorldHello, event: _Event) -> None:
        self.worlds.register(hello)
        if self.wire_log is not None and event.payload is not None:
            self.wire_log.record(hello.world_id, hello, event.payload)
        log.info("world %s (%s, %s) said hello", hello.world_id, bounded(hello.world_name, 64), hello.mode)
        self._reply(event.query, event.key, encode(self.info()))

    def _on_presence(self, event: _Event) -> None:
        world_id = keys.world_id_of(event.key)
        if self.worlds.set_alive(world_id, event.kind == "alive"):
            log.info("world %s is gone; its state is freed", world_id)

    def _decode(self, payload: bytes | None) -> Message:
        if not payload:
            raise ProtocolError(ErrorCode.MALFORMED, "empty payload")
        return decode(payload, max_bytes=self.settings.max_message_bytes)

    # planning ------------------------------------------------------------------------------------
    def _plan(self, pending: list[_PendingStep]) -> None:
        """Plan the batch at once; when that fails, each step alone, so that one world's failure stays its own."""
        if not pending:
            return
        try:
            results = self.pipeline.plan_batch([_request(p) for p in pending])
        except PlannerError as exc:  # the planner's fault, classified by the pipeline: a refusal, no traceback
            if exc.code == ErrorCode.PLANNER_FAILED and len(pending) > 1:
                for p in pending:  # one world's scene may be what broke it: the others still get their plans
                    self._plan([p])
            else:  # a timeout is the planner's, not a world's: planning each alone would only wait longer
                for p in pending:
                    self._refuse_step(p, exc)
            return
        except Exception as exc:
            if len(pending) == 1:
                log.warning(
                    "planning failed for world %s: %s", pending[0].world_id, bounded(f"{type(exc).__name__}: {exc}")
                )
                self._refuse_step(
                    pending[0], ProtocolError(ErrorCode.INTERNAL, f"planning failed: {type(exc).__name__}: {exc}")
                )
            else:
                for p in pending:
                    self._plan([p])
            return
        self.batch_sizes.append(len(pending))
        self._batches, self._planned = self._batches + 1, self._planned + len(pending)
        for p, result in zip(pending, results, strict=True):
            self._answer(p, result)

    def _answer(self, pending: _PendingStep, result: StepResult) -> None:
        # the step is counted before the world has its action: whoever reads the counts after the reply sees it
        self.worlds.count_step(pending.world_id)
        if self.worlds.get(pending.world_id) is pending.state:  # not re-announced or gone meanwhile
            pending.state.steps += 1
            pending.state.controller_memory = result.controller_memory
        payload = encode(result.action)
        if self.wire_log is not None:
            self.wire_log.record(pending.world_id, result.action, payload)
        if pending.query is not None:
            self._reply(pending.query, pending.key, payload)
        else:
            self._put(keys.action(pending.world_id), payload)
        if result.displacement_m is not None:
            self._displacement_sums_m += result.displacement_m
            self._steps_compared += 1
        for check in result.safety_checks:
            self._safety_checks[check] += 1
        if self.recorder is not None:
            # No raster when the planner needed none: the recorder's worker renders it, as the planner would have.
            raster = (
                result.raster
                if result.raster is not None
                else partial(rasterize, result.scene, pending.road_map, planner_raster_config(self.planner))
            )
            self.recorder.log_step(pending.observation, result.action, raster, result.forces_n)

    # errors ----------------------------------------------------------------------------------------
    def _ack(self, event: _Event) -> None:
        if event.query is not None:
            self._reply(event.query, event.key, encode(self.info()))

    def _refuse(self, event: _Event, error: ProtocolError) -> None:
        """Answer a refused event; never raises (it runs for input that already broke the normal path)."""
        try:
            world_id = _world_id_or_none(event.key) or _sender_world_id(event.payload)
            episode_id, step = _episode_and_step(event.payload)
            self._send_error(world_id, error, event.query, event.key, episode_id, step, event.kind)
        except Exception:
            log.exception("could not refuse an event on %s", bounded(event.key, 160))

    def _refuse_step(self, pending: _PendingStep, error: ProtocolError) -> None:
        self._send_error(
            pending.world_id,
            error,
            pending.query,
            pending.key,
            pending.observation.episode_id,
            pending.observation.step,
            "step",
        )

    def _send_error(
        self,
        world_id: str | None,
        error: ProtocolError,
        query: Any,
        key: str,
        episode_id: int | None,
        step: int | None,
        leaf: str,
    ) -> None:
        self.refusals[error.code.value] = self.refusals.get(error.code.value, 0) + 1
        self._refusal_log(world_id or "?", error, leaf)
        message = ErrorMessage(
            world_id=bounded(world_id or "unknown", 256),
            code=error.code,
            message=error.message,
            field=error.field,
            key=bounded(key, 256),
            episode_id=episode_id,
            step=step,
        )
        payload = encode(message)
        if self.wire_log is not None and world_id is not None:
            self.wire_log.record(world_id, message, payload)
        if query is not None:
            self._reply(query, key, payload)
        state = self.worlds.get(world_id) if world_id else None
        if state is not None:
            state.errors += 1
        if world_id is not None:
            self._put(keys.error(world_id), payload)
        if self.recorder is not None and world_id is not None:
            self.recorder.log_error(world_id, error.code, error.message)

    def _reply(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        """Reply and finalize at once: the querier's get() only ends when the query is dropped, and the
        loop would otherwise keep it alive until its next batch."""
        assert self._outbox is not None  # only the loop replies, and it runs between start and stop
        self._outbox.reply(query, key, payload)

    def _put(self, key: str, payload: bytes) -> None:
        assert self._outbox is not None
        self._outbox.put(key, payload)


def default_server_id() -> str:
    """Unique on a mesh: host, process and a random suffix, as one key chunk."""
    host = "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname())[:32] or "host"
    return f"{host}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


def _verified_map(message: MapMessage) -> RoadMap:
    if map_content_hash(message) != message.map_hash:
        raise ProtocolError(
            ErrorCode.INVALID,
            "map_hash is not the digest of this map's lanes, crosswalks and route "
            "(unity_protocol.codec.map_content_hash)",
            field="map_hash",
        )
    return road_map_from_message(message)


def _request(pending: _PendingStep) -> StepRequest:
    state = pending.state
    return StepRequest(
        observation=pending.observation,
        road_map=pending.road_map,
        vehicle=state.hello.vehicle,
        controller_memory=state.controller_memory,
        camera_tracker=state.camera_tracker if state.hello.perception == "camera" else None,
    )


def _world_id(key: str) -> str:
    world_id = keys.world_id_of(key)
    try:
        keys.validate_world_id(world_id)
    except ValueError as exc:
        raise ProtocolError(ErrorCode.INVALID, str(exc), field="world_id") from None
    return world_id


def _world_id_or_none(key: str) -> str | None:
    try:
        return _world_id(key)
    except (ValueError, ProtocolError):
        return None


def _sender_world_id(payload: bytes | None) -> str | None:
    """The world id of a refused message that came on a key without one (server/info), when readable and valid,
    so that the refusal also reaches that world's error key."""
    body = _body(payload)
    world_id = body.get("world_id")
    if not isinstance(world_id, str):
        return None
    try:
        keys.validate_world_id(world_id)
    except ValueError:
        return None
    return world_id


def _episode_and_step(payload: bytes | None) -> tuple[int | None, int | None]:
    """What lets a world match a refusal to its request, when the refused body says it and it is in range."""
    body = _body(payload)

    def count(name: str) -> int | None:
        value = body.get(name)
        ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_INT32
        return value if ok else None

    return count("episode_id"), count("step")


def _body(payload: bytes | None) -> dict[str, Any]:
    body = peek_header(payload).get("body")
    return body if isinstance(body, dict) else {}
