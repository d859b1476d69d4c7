"""The bcssn-sim server: one Zenoh session, any number of worlds, one planning loop.

Zenoh callbacks only enqueue (no Zenoh calls, no planning inside a callback); a single loop thread
owns all world state, drains what has arrived, answers hellos/maps/episode ends, and plans every
pending step of every world in one batch. Bad input is answered with a typed ErrorMessage on the
world's error key (and as the query's reply); it never stops the loop.
"""

import logging
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh
from pydantic import BaseModel

from bridge.convert import road_map_from_message
from bridge.session import open_session
from model.planners.base import Planner
from server.pipeline import PlanningPipeline, StepRequest, StepResult
from server.settings import ServerSettings
from server.worlds import WorldRegistry
from unity_protocol import keys
from unity_protocol.codec import decode, encode, peek_header
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import EpisodeEnd, ErrorMessage, MapMessage, Message, Observation, ServerInfo, WorldHello

if TYPE_CHECKING:  # rerun is imported only when a session is recorded
    from server.recording import SessionRecorder
    from server.background_recorder import BackgroundRecorder

log = logging.getLogger(__name__)

CAPABILITIES = ["lockstep", "streaming", "camera-perception", "batched-planning"]


@dataclass
class _Event:
    """Something a Zenoh callback saw. ``query`` is set for requests that expect a reply."""

    kind: str  # info | step | map | episode | observation | alive | gone
    key: str
    payload: bytes | None = None
    query: Any = None


@dataclass
class _PendingStep:
    world_id: str
    observation: Observation
    query: Any  # None for streaming observations: the action is put on the action key


class ServerStats(BaseModel):
    planner: str
    batches: int
    mean_batch_size: float
    ade_m: float | None  # None: no reference planner compared
    fde_m: float | None
    steps_compared: int

    def write(self, path: Path) -> None:
        path.write_text(self.model_dump_json(indent=2))


class Server:
    """Use as a context manager, or ``start()`` / ``stop()``; ``wait()`` blocks until stopped."""

    def __init__(self, settings: ServerSettings, planner: Planner, recorder: "SessionRecorder | None" = None,
                 reference_planner: Planner | None = None) -> None:
        self.settings = settings
        self.planner = planner
        self.recorder = _background(recorder)
        self.pipeline = PlanningPipeline(planner, reference=reference_planner)
        self.worlds = WorldRegistry()
        self.batch_sizes: list[int] = []
        self.displacements_m: list[tuple[float, float]] = []
        self._events: queue.Queue[_Event] = queue.Queue()
        self._stop = threading.Event()
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._thread: threading.Thread | None = None

    # lifecycle -----------------------------------------------------------------------------------
    def start(self) -> "Server":
        s = self.settings
        listen = s.listen if not s.connect or "listen" in s.model_fields_set else []
        self._session = open_session(s.zenoh_mode, listen=listen, connect=s.connect or None)
        session = self._session
        queries = {keys.SERVER_INFO: "info", keys.ALL_WORLDS_STEP: "step", keys.ALL_WORLDS_MAP: "map",
                   keys.ALL_WORLDS_EPISODE: "episode"}
        puts = {keys.ALL_WORLDS_OBSERVATION: "observation", keys.ALL_WORLDS_MAP: "map"}
        self._entities = [
            *(session.declare_queryable(key, self._enqueue_query(kind)) for key, kind in queries.items()),
            *(session.declare_subscriber(key, self._enqueue_sample(kind)) for key, kind in puts.items()),
            session.liveliness().declare_subscriber(keys.ALL_WORLDS_ALIVE, self._on_liveliness, history=True),
        ]
        self._thread = threading.Thread(target=self._loop, name="bcssn-server-loop", daemon=True)
        self._thread.start()
        log.info("server %s listening on %s (mode %s), planner %s", s.server_id, listen or "-", s.zenoh_mode, self.planner.name)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        for entity in self._entities:
            entity.undeclare()
        self._entities = []
        if self._session is not None:
            self._session.close()
            self._session = None
        if self.recorder is not None:
            self.recorder.close()

    def wait(self) -> None:
        while not self._stop.wait(0.2):
            pass

    def request_stop(self) -> None:
        """Safe from a signal handler: the loop notices and ``wait()`` returns."""
        self._stop.set()

    def __enter__(self) -> "Server":
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()

    def stats(self) -> "ServerStats":
        """Figures only the server sees: batching, and ADE/FDE when a reference planner runs."""
        ade, fde = (map(float, np.mean(self.displacements_m, axis=0)) if self.displacements_m else (None, None))
        return ServerStats(planner=self.planner.name, batches=len(self.batch_sizes),
                           mean_batch_size=float(np.mean(self.batch_sizes)) if self.batch_sizes else 0.0,
                           ade_m=ade, fde_m=fde, steps_compared=len(self.displacements_m))

    def info(self) -> ServerInfo:
        return ServerInfo(server_id=self.settings.server_id, planner=self.planner.name, capabilities=CAPABILITIES,
                          max_message_bytes=self.settings.max_message_bytes, worlds=len(self.worlds))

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
        while not self._stop.is_set():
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

    def _handle(self, events: list[_Event]) -> None:
        steps: dict[str, list[_PendingStep]] = {}
        for event in events:
            try:
                pending = self._dispatch(event)
            except ProtocolError as exc:
                self._refuse(event, exc)
                continue
            except Exception as exc:  # a bug must not stop the other worlds; the world is told
                log.exception("internal error on %s", event.key)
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
            return self._on_info(event)
        world_id = keys.world_id_of(event.key)
        message = self._decode(event.payload)
        if getattr(message, "world_id", world_id) != world_id:
            raise ProtocolError(ErrorCode.INVALID, f"message for world {message.world_id!r} sent on the key of "
                                f"{world_id!r}", field="world_id")
        expected = {"step": Observation, "observation": Observation, "map": MapMessage, "episode": EpisodeEnd}[event.kind]
        if not isinstance(message, expected):
            raise ProtocolError(ErrorCode.MALFORMED, f"expected {expected.__name__} on {event.key}, got {message.kind}",
                                field="type")
        state = self.worlds.get(world_id)
        if state is None:
            raise ProtocolError(ErrorCode.UNKNOWN_WORLD, f"world {world_id!r} has not said hello (query "
                                f"{keys.SERVER_INFO} with a WorldHello first)")
        if isinstance(message, MapMessage):
            state.start_episode(message.episode_id, road_map_from_message(message))
            if self.recorder is not None:
                self.recorder.log_episode_start(world_id, message.episode_id, message.scenario or "unknown",
                                                message.seed if message.seed is not None else -1, self.planner.name)
            self._ack(event)
        elif isinstance(message, EpisodeEnd):
            if self.recorder is not None:
                self.recorder.log_episode_end(world_id, message, self.planner.name)
            self._ack(event)
        else:
            if message.episode_id not in state.road_maps:
                raise ProtocolError(ErrorCode.NO_MAP, f"no map for episode {message.episode_id}: send the episode's "
                                    f"MapMessage on {keys.map_(world_id)} first", field="episode_id")
            return _PendingStep(world_id, message, event.query)
        return None

    def _on_info(self, event: _Event) -> None:
        if event.payload:
            hello = self._decode(event.payload)
            if not isinstance(hello, WorldHello):
                raise ProtocolError(ErrorCode.MALFORMED, f"{keys.SERVER_INFO} takes a WorldHello payload, got {hello.kind}",
                                    field="type")
            keys.validate_world_id(hello.world_id)
            self.worlds.register(hello)
            log.info("world %s (%s, %s) said hello", hello.world_id, hello.world_name, hello.mode)
        _reply(event.query, keys.SERVER_INFO, encode(self.info()))
        return None

    def _on_presence(self, event: _Event) -> None:
        world_id = keys.world_id_of(event.key)
        if event.kind == "gone" and self.worlds.forget(world_id):
            log.info("world %s is gone; its state is freed", world_id)

    def _decode(self, payload: bytes | None) -> Message:
        if not payload:
            raise ProtocolError(ErrorCode.MALFORMED, "empty payload")
        return decode(payload, max_bytes=self.settings.max_message_bytes)

    # planning ------------------------------------------------------------------------------------
    def _plan(self, pending: list[_PendingStep]) -> None:
        if not pending:
            return
        requests = []
        for p in pending:
            state = self.worlds.get(p.world_id)
            requests.append(StepRequest(observation=p.observation, road_map=state.road_maps[p.observation.episode_id],
                                        vehicle=state.hello.vehicle, controller_memory=state.controller_memory,
                                        camera_tracker=state.camera_tracker if state.hello.perception == "camera" else None))
        try:
            results = self.pipeline.plan_batch(requests)
        except Exception as exc:
            log.exception("planning failed for a batch of %d", len(pending))
            for p in pending:
                self._refuse_step(p, ProtocolError(ErrorCode.INTERNAL, f"planning failed: {type(exc).__name__}: {exc}"))
            return
        self.batch_sizes.append(len(pending))
        for p, result in zip(pending, results):
            self._answer(p, result)

    def _answer(self, pending: _PendingStep, result: StepResult) -> None:
        payload = encode(result.action)
        if pending.query is not None:
            _reply(pending.query, keys.step(pending.world_id), payload)
        else:
            self._session.put(keys.action(pending.world_id), payload)
        state = self.worlds.get(pending.world_id)
        if state is not None:
            state.steps += 1
            state.controller_memory = result.controller_memory
        if result.displacement_m is not None:
            self.displacements_m.append(result.displacement_m)
        if self.recorder is not None and state is not None:
            road_map = state.road_maps[pending.observation.episode_id]
            self.recorder.log_step(pending.observation, result.action, result.raster, result.forces_n, result.scene, road_map)

    # errors ----------------------------------------------------------------------------------------
    def _ack(self, event: _Event) -> None:
        if event.query is not None:
            _reply(event.query, event.key, encode(self.info()))

    def _refuse(self, event: _Event, error: ProtocolError) -> None:
        try:
            world_id = keys.world_id_of(event.key)
        except ValueError:
            world_id = _hello_world_id(event.payload)
        self._send_error(world_id, error, event.query, event.key)

    def _refuse_step(self, pending: _PendingStep, error: ProtocolError) -> None:
        self._send_error(pending.world_id, error, pending.query, keys.step(pending.world_id), pending.observation.step)

    def _send_error(self, world_id: str | None, error: ProtocolError, query: Any, key: str, step: int | None = None) -> None:
        log.warning("refused a message from world %s: %s", world_id or "?", error)
        message = ErrorMessage(world_id=world_id or "unknown", code=error.code, message=error.message,
                               field=error.field, step=step)
        payload = encode(message)
        if query is not None:
            _reply(query, key, payload)
        state = self.worlds.get(world_id) if world_id else None
        if state is not None:
            state.errors += 1
        if world_id is not None and _valid_world_id(world_id):
            self._session.put(keys.error(world_id), payload)
        if self.recorder is not None and world_id is not None:
            self.recorder.log_error(world_id, error.code, error.message)


def _background(recorder: "SessionRecorder | None") -> "BackgroundRecorder | None":
    if recorder is None:
        return None
    from server.background_recorder import BackgroundRecorder

    return BackgroundRecorder(recorder)


def _reply(query: zenoh.Query, key: str, payload: bytes) -> None:
    """Reply and finalize at once: the querier's get() only ends when the query is dropped, and the
    loop would otherwise keep it alive until its next batch."""
    query.reply(key, payload)
    query.drop()


def _valid_world_id(world_id: str) -> bool:
    try:
        keys.validate_world_id(world_id)
    except ValueError:
        return False
    return True


def _hello_world_id(payload: bytes | None) -> str | None:
    """The world id of a refused hello, when readable, so that the refusal also reaches its error key."""
    body = peek_header(payload).get("body")
    world_id = body.get("world_id") if isinstance(body, dict) else None
    return world_id if isinstance(world_id, str) else None
