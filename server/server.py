"""The bcssn-sim server: one Zenoh session, any number of worlds, one planning loop.

Zenoh callbacks only enqueue (no Zenoh calls, no planning inside a callback); a single loop thread
owns all world state, drains what has arrived, answers hellos/maps/episode ends, and plans every
pending step of every world in one batch.

Faults stay where they start: bad input is answered with a typed ErrorMessage on the world's error key
(and as the query's reply) and logged as one short line; a failure while handling one event or one
world's step is refused for that world alone. If the loop itself cannot go on, ``failure`` is set and
``wait()`` returns, so that the process exits non-zero instead of living on deaf.
"""

import ctypes
import ctypes.util
import dataclasses
import logging
import os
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
from bridge.session import access_control_enabled, open_session
from model.planners.base import Planner, planner_raster_config
from model.raster import present_channels, rasterize
from model.scene import RoadMap, SceneFrame
from server.batch import BatchReply, batch_observation, batch_scene
from server.inbox import Inbox, InboxLimits
from server.outbox import Outbox
from server.pipeline import PlannerError, PlanningPipeline, StepRequest, StepResult, has_safety_layer
from server.settings import ServerSettings
from server.worlds import WorldRegistry, WorldState
from unity_protocol import keys
from unity_protocol.codec import DecodedBatch, decode, decode_observation_batch, encode, map_content_hash
from unity_protocol.errors import ErrorCode, ProtocolError, bounded
from unity_protocol.messages import (
    MAX_INT32,
    POOL_BATCH_CAPABILITY,
    BatchObservation,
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

CAPABILITIES = [
    "lockstep",
    "streaming",
    "camera-perception",
    "batched-planning",
    "server-scoped-keys",
    "map-reuse",
    POOL_BATCH_CAPABILITY,
]
LOAD_CAPABILITY = "load"
"""Listed when ServerInfo.worlds is the server's load; without it the field is 0 and means nothing (withheld)."""
SWEEP_INTERVAL_S = 1.0
REFUSED_QUERIES_KEPT = 256
"""Over-quota queries kept to be answered rate_limited; past that they end unanswered (the querier times out)."""
TRIM_AFTER_BYTES = 64 * 1024 * 1024
"""Payload bytes handled since the last trim after which the loop returns the C heap's free memory (during a burst)."""
TRIM_QUIET_BYTES = 1024 * 1024
"""A second with fewer payload bytes than this ends a burst: what was handled since the last trim (this much or
more) is trimmed then, so that a burst's tail, under TRIM_AFTER_BYTES, is not kept."""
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

    kind: str  # info | info-unscoped | hello | step | map | episode | observation
    key: str
    payload: bytes | None = None
    query: Any = None


@dataclass
class _PendingStep:
    """A step to plan, with everything it needs taken when it arrived: a hello or a vanished token in the
    same batch replaces or frees the world's state, and must not change what this step is planned with."""

    world_id: str
    observation: Observation
    query: Any  # None for streaming observations (the action is put on the action key) and a pool's batch
    key: str
    state: WorldState
    road_map: RoadMap
    batch: BatchReply | None = None  # set: one world of a pool's batch, answered in the batch's one reply
    slot: int = 0  # its place in the batch
    scene: SceneFrame | None = None  # a batch world's scene, made from the batch's columns

    @property
    def streaming(self) -> bool:
        return self.query is None and self.batch is None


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


class _Throttle:
    """At most one line per key per ``interval_s``, and at most ``per_interval`` lines of all keys together,
    each with a count of what it did not print: what senders cause must not become a flood of log."""

    def __init__(self, interval_s: float = 1.0, per_interval: int = 20) -> None:
        self.interval_s, self.per_interval = interval_s, per_interval
        self._last: dict[tuple[str, ...], tuple[float, int]] = {}
        self._window_s, self._in_window, self._over = -float("inf"), 0, 0

    def __call__(self, key: tuple[str, ...], now_s: float | None = None) -> str | None:
        """None: do not print; else the suffix to print (a count of the lines held back, or "")."""
        now = time.monotonic() if now_s is None else now_s
        last, suppressed = self._last.get(key, (-float("inf"), 0))
        if now - last < self.interval_s:
            self._last[key] = (last, suppressed + 1)
            return None
        if now - self._window_s >= self.interval_s:
            self._window_s, self._in_window = now, 0
        if self._in_window >= self.per_interval:  # many keys at once (a sender inventing world ids): count, not keep
            self._over += 1
            return None
        self._in_window += 1
        if len(self._last) > 10_000:  # keys are the senders' choice: bound the table too
            self.forget_quiet(now + self.interval_s)
        self._last[key] = (now, 0)
        held = suppressed + self._over
        self._over = 0
        return f" (+{held} more lines held back)" if held else ""

    def forget_quiet(self, now_s: float) -> None:
        """Drop the keys that would print again anyway (their interval is over); what they held back is told with the
        next line of any key. Keys are the senders' choice: kept, they would hold memory long after a flood."""
        for key, (last, suppressed) in list(self._last.items()):
            if now_s - last >= self.interval_s:
                del self._last[key]
                self._over += suppressed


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
        self.worlds = WorldRegistry(settings.idle_timeout_s, settings.hello_grace_s)
        self.batch_sizes: deque[int] = deque(maxlen=10_000)  # the latest batches; totals below cover them all
        self._batches, self._planned = 0, 0
        self._displacement_sums_m, self._steps_compared = np.zeros(2), 0
        self._safety_checks: Counter[str] = Counter()
        self.refusals: dict[str, int] = {}
        self.failure: BaseException | None = None
        self._log_throttle = _Throttle()
        limits = settings.model_dump(include={f.name for f in dataclasses.fields(InboxLimits)})
        self._events: Inbox[_Event] = Inbox(InboxLimits(**limits, inbox_sources=2 * settings.max_worlds + 16))
        # filled by callbacks, emptied by the loop, under _side_lock: what the inbox refused, and presence changes
        self._side_lock = threading.Lock()
        self._refused_queries: deque[tuple[_Event, ProtocolError]] = deque(maxlen=REFUSED_QUERIES_KEPT)
        self._refused_puts: Counter[str] = Counter()  # source -> puts dropped unread since the last report
        self._presence: dict[str, tuple[bool, bool]] = {}  # world id -> (a token went, alive now)
        self._bytes_since_trim = 0
        self._bytes_at_sweep = 0  # _bytes_since_trim at the previous sweep
        self.unscoped_hello = False  # set by start: the 1.0 hello on server/info is accepted
        self.reports_load = True  # set by start: ServerInfo says how many worlds are registered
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
        acl = access_control_enabled(s.zenoh_config)
        if acl and s.unscoped_hello:
            raise ValueError(
                "unscoped_hello is refused under an ACL: a hello on server/info names any world id, and the ACL "
                "lets every world query server/**; worlds say hello on their own keys"
            )
        self.unscoped_hello = self.serves_unscoped and (s.unscoped_hello if s.unscoped_hello is not None else not acl)
        # Under an ACL the worlds are tenants: a count that moves when any world registers tells each of them when
        # the others come and go.
        self.reports_load = s.report_load if s.report_load is not None else not acl
        _limit_malloc_arenas()  # before Zenoh's threads and the loop's exist: they share the arenas that trim empties
        self._session = open_session(
            s.zenoh_mode,
            listen=listen,
            connect=s.connect or None,
            config_file=s.zenoh_config,
            max_message_bytes=s.max_message_bytes,
        )
        self._outbox = Outbox(self._session)
        try:
            self._entities = self._declare(self._session)
        except BaseException:  # __exit__ never runs when __enter__ fails: close the session here
            self.stop()
            raise
        self._thread = threading.Thread(target=self._loop, name="bcssn-server-loop", daemon=True)
        self._thread.start()
        log.info(
            "server %s listening on %s (mode %s), planner %s, unscoped keys %s, hello on server/info %s",
            self.server_id,
            listen if listen is not None else "the config file's endpoints",
            s.zenoh_mode,
            self.planner.name,
            "served" if self.serves_unscoped else "not served",
            "accepted" if self.unscoped_hello else "refused",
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
        queries[keys.all_worlds("batch", self.server_id)] = "batch"  # pools speak to one server: scoped only
        if self.serves_unscoped:
            queries[keys.SERVER_INFO] = "info-unscoped"
        return [
            *(session.declare_queryable(key, self._enqueue_query(kind)) for key, kind in queries.items()),
            *(session.declare_subscriber(key, self._enqueue_sample(kind)) for key, kind in puts.items()),
            session.liveliness().declare_subscriber(keys.ALL_WORLDS_ALIVE, self._on_liveliness, history=True),
            session.liveliness().declare_token(keys.server_alive(self.server_id)),
        ]

    def stop(self) -> None:
        """Within about two seconds whatever the backlog: the loop ends after the event it is handling, what is
        still in the inbox is dropped, and the outbox sends for at most a second."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)  # a batch the planner is still planning goes on, without its replies
            self._thread = None
        dropped = self._events.clear()
        if dropped:
            log.warning("the stopping server dropped %d messages it had not handled", dropped)
        if self._outbox is not None:  # after the loop: what it answered still goes out, before the session closes
            self._outbox.close(timeout_s=0.5)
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
            capabilities=[*CAPABILITIES, *([LOAD_CAPABILITY] if self.reports_load else [])],
            max_message_bytes=self.settings.max_message_bytes,
            worlds=len(self.worlds) if self.reports_load else 0,
        )

    def inbox_stats(self) -> dict[str, int]:
        """What the inbox holds now and what it refused, by reason (for tests and benchmarks)."""
        return {"queued": len(self._events), "queued_bytes": self._events.queued_bytes, **self._events.refused}

    # Zenoh callbacks: enqueue only ----------------------------------------------------------------
    # A callback offers its event to the inbox, which copies the payload out of Zenoh only when the sender is
    # within its quotas; what is refused is counted (puts) or kept to be answered rate_limited (queries).
    def _enqueue_query(self, kind: str) -> Callable[[zenoh.Query], None]:
        def on_query(query: zenoh.Query) -> None:
            key, zbytes = str(query.key_expr), query.payload
            nbytes = len(zbytes) if zbytes is not None else 0
            refused = self._events.offer(
                _source_of(key),
                nbytes,
                lambda: _Event(kind, key, zbytes.to_bytes() if zbytes is not None else None, query),
                costly=kind == "map",
            )
            if refused:
                with self._side_lock:
                    self._refused_queries.append((_Event(kind, key, None, query), self._refusal(refused, nbytes)))

        return on_query

    def _enqueue_sample(self, kind: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            key, zbytes = str(sample.key_expr), sample.payload
            source = _source_of(key)
            refused = self._events.offer(
                source,
                len(zbytes),
                lambda: _Event(kind, key, zbytes.to_bytes()),
                replaceable=kind == "observation",
                costly=kind == "map",
            )
            if refused:
                with self._side_lock:
                    self._refused_puts[source] += 1

        return on_sample

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        """Presence changes are folded per world (did a token go; is one there now), so that they cost nothing
        per change and none is lost: a world's state is freed when a token went, whatever came after."""
        alive = sample.kind == zenoh.SampleKind.PUT
        try:
            world_id = keys.world_id_of(str(sample.key_expr))
        except ValueError:
            return
        with self._side_lock:
            went, _ = self._presence.get(world_id, (False, False))
            self._presence[world_id] = (went or not alive, alive)
        self._events.notify()

    def _refusal(self, reason: str, nbytes: int) -> ProtocolError:
        if reason == "oversized":
            return ProtocolError(
                ErrorCode.OVERSIZED,
                f"message of {nbytes} bytes exceeds the limit of {self.settings.max_message_bytes}",
            )
        what = {
            "source_pending": f"more than {self.settings.world_pending} of this world's messages are waiting",
            "source_rate": f"over this world's quota of {self.settings.world_messages_per_s:g} messages and "
            f"{self.settings.world_bytes_per_s} bytes per second",
            "source_maps": f"over this world's quota of {self._events.limits.world_maps_per_s:g} maps per second",
            "inbox_sources": f"the server tracks its most senders ({self._events.limits.inbox_sources}); try later",
        }.get(reason, "the server's inbox is full")
        return ProtocolError(ErrorCode.RATE_LIMITED, f"{what}: dropped unread; slow down")

    # the loop --------------------------------------------------------------------------------------
    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                self._sweep()
                self._answer_refused()
                self._apply_presence()
                was_idle = len(self._events) == 0
                if not self._events.wait(0.1):
                    continue
                if was_idle and self.settings.batch_window_ms > 0:  # let near-simultaneous requests meet
                    time.sleep(self.settings.batch_window_ms / 1e3)
                self._apply_presence()
                self._handle(self._events.take_round())
        except BaseException as exc:  # every known fault is handled per event; this is a bug in the loop itself
            log.critical("the planning loop failed; the server stops (exit non-zero)", exc_info=True)
            self.failure = exc
            self._stop.set()

    def _sweep(self) -> None:
        now = time.monotonic()
        if now < self._next_sweep_s:
            return
        self._next_sweep_s = now + SWEEP_INTERVAL_S
        self._log_throttle.forget_quiet(now)
        forgotten = self.worlds.forget_idle(now)
        for world_id in forgotten:
            if (more := self._log_throttle(("idle",))) is not None:
                log.info(
                    "world %s holds no liveliness token and sent no map %.0f s after its hello or nothing for %.0f s; "
                    "its state is freed%s",
                    world_id,
                    self.worlds.hello_grace_s,
                    self.settings.idle_timeout_s,
                    more,
                )
        self._trim_after_burst(worlds_freed=bool(forgotten))
        with self._side_lock:
            dropped, self._refused_puts = self._refused_puts, Counter()
        for source, count in dropped.items():  # one rate_limited error per world and second, with the count
            error = ProtocolError(ErrorCode.RATE_LIMITED, f"{count} messages dropped unread in the last second")
            self._send_error(_valid_world_id(source), error, None, source, None, None, "put")

    def _answer_refused(self) -> None:
        """Answer the queries the inbox refused unread: oversized as any refusal; rate_limited as the reply, and on
        the world's error key once a second with a count (``_sweep``)."""
        with self._side_lock:
            refused = list(self._refused_queries)
            self._refused_queries.clear()
        for event, error in refused:
            world_id = _valid_world_id(_source_of(event.key))
            if error.code != ErrorCode.RATE_LIMITED:
                self._send_error(world_id, error, event.query, event.key, None, None, event.kind)
                continue
            self._count_refusal(world_id, error, event.kind)
            self._reply(event.query, event.key, encode(_error_message(world_id, error, event.key, None, None)))
            if world_id is not None:
                with self._side_lock:
                    self._refused_puts[world_id] += 1

    def _apply_presence(self) -> None:
        with self._side_lock:
            changes, self._presence = self._presence, {}
        for world_id, (went, alive) in changes.items():
            if went and self.worlds.set_alive(world_id, False):
                if (more := self._log_throttle(("gone",))) is not None:
                    log.info("world %s is gone; its state is freed%s", world_id, more)
            if alive:
                self.worlds.set_alive(world_id, True)

    def _trim_after_burst(self, worlds_freed: bool) -> None:
        """Once a second after a burst of large payloads, or when forgotten worlds' state was freed, hand the C heap's
        free pages back to the system (glibc keeps them in its arenas otherwise, and a flood's RSS stayed for good;
        bench/flood.py measures it). A hello flood's worlds are freed seconds after its payloads: trimmed then too."""
        handled = self._bytes_since_trim
        burst_ended = handled >= TRIM_QUIET_BYTES and handled - self._bytes_at_sweep < TRIM_QUIET_BYTES
        if handled >= TRIM_AFTER_BYTES or burst_ended or worlds_freed:
            handled = self._bytes_since_trim = 0
            _malloc_trim()
        self._bytes_at_sweep = handled

    def _handle(self, events: list[_Event]) -> None:
        """One round (one event per source): its steps are planned and answered before its maps are decoded, so
        that a world's step does not wait for another world's map (a round holds at most one event of a world,
        so no step here needs a map of this round)."""
        maps = [event for event in events if event.kind == "map"]
        if maps:
            self._handle([event for event in events if event.kind != "map"])
            events = maps
        steps: dict[str, list[_PendingStep]] = {}
        for event in events:
            if self._stop.is_set():  # a stop does not wait for the backlog
                return
            self._bytes_since_trim += len(event.payload or b"")
            try:
                pendings = self._dispatch_batch(event) if event.kind == "batch" else [self._dispatch(event)]
            except ProtocolError as exc:
                self._refuse(event, exc)
                continue
            except Exception as exc:  # a bug must not stop the other worlds; the world is told
                log.exception("internal error on %s", bounded(event.key, 160))
                self._refuse(event, ProtocolError(ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}"))
                continue
            for pending in pendings:
                if pending is None:
                    continue
                queued = steps.setdefault(pending.world_id, [])
                if pending.streaming:  # streaming: the latest observation of a world wins
                    queued[:] = [p for p in queued if not p.streaming]
                queued.append(pending)
        self._plan([p for queued in steps.values() for p in queued])

    def _dispatch(self, event: _Event) -> _PendingStep | None:
        if event.kind in ("info", "info-unscoped"):
            self._on_info(event)
            return None
        world_id = _world_id(event.key)
        if event.kind == "hello":
            self._check_room(world_id)  # before decoding: a flood of hellos for new ids past the cap costs no parse
        message = self._decode(event.payload)
        try:
            return self._dispatch_message(event, world_id, message)
        except ProtocolError as exc:  # what the refusal quotes, from the message decoded once
            if exc.header is None:
                exc.header = {"body": message.model_dump(include={"episode_id", "step"})}
            raise

    def _dispatch_batch(self, event: _Event) -> list[_PendingStep | None]:
        """A pool's ObservationBatch: a step for each world that may be planned; the others refused in the reply.
        What spoils the whole batch (framing, version, columns, pool id) is a ProtocolError, refused as any event."""
        pool_id = _world_id(event.key)
        if not event.payload:
            raise ProtocolError(ErrorCode.MALFORMED, "empty payload")
        batch = decode_observation_batch(event.payload, max_bytes=self.settings.max_message_bytes)
        if batch.pool_id != pool_id:
            raise ProtocolError(
                ErrorCode.INVALID, f"batch of pool {batch.pool_id!r} sent on the key of {pool_id!r}", field="pool_id"
            )
        reply = BatchReply(event.query, event.key, pool_id, len(batch.worlds))
        pendings: list[_PendingStep | None] = []
        for slot, part in enumerate(batch.worlds):
            try:
                if isinstance(part, ProtocolError):
                    raise part
                pendings.append(self._batch_step(event, batch, reply, slot, part))
            except ProtocolError as exc:
                self._refuse_in_batch(reply, slot, exc, None if isinstance(part, ProtocolError) else part)
        return pendings

    def _batch_step(
        self, event: _Event, batch: DecodedBatch, reply: BatchReply, slot: int, part: BatchObservation
    ) -> _PendingStep:
        """World ``slot`` of a batch, checked as a step on its own key is, and that its hello named this pool (so
        that a pool speaks only for the worlds that said, on their own keys, that it speaks for them)."""
        state = self.worlds.touch(part.world_id)
        if state is None:
            raise ProtocolError(
                ErrorCode.UNKNOWN_WORLD,
                f"world {part.world_id!r} has not said hello (query "
                f"{keys.hello(part.world_id, self.server_id)} with a WorldHello naming pool {reply.pool_id!r})",
                field=f"worlds.{slot}.world_id",
            )
        if state.hello.pool_id != reply.pool_id:
            raise ProtocolError(
                ErrorCode.INVALID,
                f"world {part.world_id!r} is not in pool {reply.pool_id!r} (its hello named "
                f"{state.hello.pool_id!r}): it sends its own steps, or its hello names this pool",
                field=f"worlds.{slot}.world_id",
            )
        if state.hello.perception == "camera":
            raise ProtocolError(
                ErrorCode.INVALID,
                "a batch carries no camera: a world with camera perception sends Observations",
                field=f"worlds.{slot}",
            )
        road_map = state.road_maps.get(part.episode_id)
        if road_map is None:
            raise ProtocolError(
                ErrorCode.NO_MAP,
                f"no map for episode {part.episode_id}: send the episode's "
                f"MapMessage on {keys.map_(part.world_id, self.server_id)} first",
                field=f"worlds.{slot}.episode_id",
            )
        scene = batch_scene(batch, slot, part)
        recorded = self.recorder is not None or self.wire_log is not None
        observation = batch_observation(part, scene, with_agents=recorded)
        if self.wire_log is not None:
            self.wire_log.record(part.world_id, observation, encode(observation))
        return _PendingStep(part.world_id, observation, None, event.key, state, road_map, reply, slot, scene)

    def _dispatch_message(self, event: _Event, world_id: str, message: Message) -> _PendingStep | None:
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
                    road_map=state.road_maps.get(message.episode_id),  # the worker computes its infractions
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
            hello = self._decode(event.payload)  # first: another major version is told so
            if event.kind != "info-unscoped" or not self.unscoped_hello:
                raise ProtocolError(
                    ErrorCode.INVALID,
                    f"this server takes no hello on {bounded(event.key, 80)}: query "
                    f"{keys.PREFIX}/world/{{world_id}}/server/{self.server_id}/hello with the WorldHello",
                    field="type",
                )
            if not isinstance(hello, WorldHello):
                raise ProtocolError(
                    ErrorCode.MALFORMED,
                    f"{keys.SERVER_INFO} takes a WorldHello payload, got {hello.kind}",
                    field="type",
                )
            self._check_room(hello.world_id)  # a hello on its own key was checked before it was parsed
            self._hello(hello, event)
        else:
            # On this server's own key, not the query's (a wildcard for discovery): Zenoh's default consolidation
            # keeps one reply per key, so replies on one shared key hid every server but one.
            own = keys.server_info(self.server_id) if event.kind == "info" else event.key
            self._reply(event.query, own, encode(self.info()))

    def _check_room(self, world_id: str) -> None:
        """ProtocolError(RATE_LIMITED) for a hello of a new world while the server holds its most worlds."""
        if world_id not in self.worlds and len(self.worlds) >= self.settings.max_worlds:
            raise ProtocolError(
                ErrorCode.RATE_LIMITED,
                f"this server holds its most worlds ({self.settings.max_worlds}); try another server or later",
            )

    def _hello(self, hello: WorldHello, event: _Event) -> None:
        self.worlds.register(hello)
        if self.wire_log is not None and event.payload is not None:
            self.wire_log.record(hello.world_id, hello, event.payload)
        if (more := self._log_throttle(("hello",))) is not None:
            log.info("world %s (%s, %s) said hello%s", hello.world_id, bounded(hello.world_name, 64), hello.mode, more)
        self._reply(event.query, event.key, encode(self.info()))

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
        if pending.batch is not None:
            if self.wire_log is not None:
                self.wire_log.record(pending.world_id, result.action, encode(result.action))
            pending.batch.plan(pending.slot, result)
            self._reply_if_complete(pending.batch)
        else:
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
                present_channels(result.raster)  # a raster with history: its current frame
                if result.raster is not None
                else partial(rasterize, result.scene, pending.road_map, planner_raster_config(self.planner))
            )
            self.recorder.log_step(pending.observation, result.action, raster, result.forces_n)

    # errors ----------------------------------------------------------------------------------------
    def _ack(self, event: _Event) -> None:
        if event.query is not None:
            self._reply(event.query, event.key, encode(self.info()))

    def _refuse(self, event: _Event, error: ProtocolError) -> None:
        """Answer a refused event; never raises (it runs for input that already broke the normal path). The world
        is the key's alone: a refusal on a key without a world id (server/info) is the query's reply only, so that
        no sender can put errors on another world's error key. The refused header is the decoder's, not re-parsed."""
        try:
            episode_id, step = _episode_and_step(error.header)
            self._send_error(_world_id_or_none(event.key), error, event.query, event.key, episode_id, step, event.kind)
        except Exception:
            log.exception("could not refuse an event on %s", bounded(event.key, 160))

    def _refuse_step(self, pending: _PendingStep, error: ProtocolError) -> None:
        if pending.batch is not None:
            part = pending.observation
            self._refuse_in_batch(pending.batch, pending.slot, error, part)
            return
        self._send_error(
            pending.world_id,
            error,
            pending.query,
            pending.key,
            pending.observation.episode_id,
            pending.observation.step,
            "step",
        )

    def _refuse_in_batch(
        self, reply: BatchReply, slot: int, error: ProtocolError, part: BatchObservation | Observation | None
    ) -> None:
        """A batch world's refusal goes in the batch's reply only: not on the world's error key, which the pool
        may not own (a world outside its scope), and not as a reply of its own."""
        world_id: str | None
        episode_id: int | None
        step: int | None
        if part is not None:
            world_id, episode_id, step = part.world_id, part.episode_id, part.step
            state = self.worlds.get(world_id)
            if state is not None and state.hello.pool_id == reply.pool_id:
                state.errors += 1
        else:
            episode_id, step = _episode_and_step(error.header)
            raw = (error.header or {}).get("body", {}).get("world_id")
            world_id = bounded(raw, 64) if isinstance(raw, str) else None
        self._count_refusal(world_id, error, "batch")
        reply.refuse(slot, world_id, episode_id, step, error)
        self._reply_if_complete(reply)

    def _reply_if_complete(self, reply: BatchReply) -> None:
        if reply.complete:
            self._reply(reply.query, reply.key, reply.payload())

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
        self._count_refusal(world_id, error, leaf)
        message = _error_message(world_id, error, key, episode_id, step)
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
        if self.recorder is not None and world_id is not None and error.code != ErrorCode.RATE_LIMITED:
            self.recorder.log_error(world_id, error.code, error.message)

    def _count_refusal(self, world_id: str | None, error: ProtocolError, leaf: str) -> None:
        self.refusals[error.code.value] = self.refusals.get(error.code.value, 0) + 1
        if (more := self._log_throttle(("refused", world_id or "?", error.code.value))) is not None:
            log.warning("refused %s from world %s: %s%s", leaf, world_id or "?", error, more)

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
        scene=pending.scene,
        camera_tracker=state.camera_tracker if state.hello.perception == "camera" else None,
        history=state.history,
    )


def _error_message(
    world_id: str | None, error: ProtocolError, key: str, episode_id: int | None, step: int | None
) -> ErrorMessage:
    return ErrorMessage(
        world_id=bounded(world_id or "unknown", 256),
        code=error.code,
        message=error.message,
        field=error.field,
        key=bounded(key, 256),
        episode_id=episode_id,
        step=step,
    )


def _source_of(key: str) -> str:
    """Whose quota a message counts against: the world id chunk of a world key, else the shared server keys."""
    parts = key.split("/", 4)
    return parts[3] if len(parts) > 4 and parts[2] == "world" else "server"


def _valid_world_id(source: str) -> str | None:
    try:
        keys.validate_world_id(source)
    except ValueError:
        return None
    return None if source == "server" else source


def _world_id(key: str) -> str:
    """The world id of a world key; a wildcard query (``bcssn/v1/**``) or any other key is a typed refusal."""
    try:
        world_id = keys.world_id_of(key)
    except ValueError as exc:
        raise ProtocolError(ErrorCode.INVALID, str(exc), field="key") from None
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


def _episode_and_step(header: dict[str, Any] | None) -> tuple[int | None, int | None]:
    """What lets a world match a refusal to its request, when the refused body says it and it is in range."""
    found = (header or {}).get("body")
    body = found if isinstance(found, dict) else {}

    def count(name: str) -> int | None:
        value = body.get(name)
        ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_INT32
        return value if ok else None

    return count("episode_id"), count("step")


_LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6") if os.name == "posix" else None
MALLOC_ARENAS = 2
"""glibc malloc arenas the server's threads share (``M_ARENA_MAX``; the ``MALLOC_ARENA_MAX`` variable overrides it).
``malloc_trim`` empties every arena's free pages but shrinks only the main arena's top: each thread arena keeps a
top of up to twice the largest message freed in it, and with glibc's default (8 per core) Zenoh's receiving
threads and the loop held ~28 MB after a flood of 4 MB headers (bench/flood.py: 117.7 -> 145.7 MB; 117.4 -> 121.4
with two arenas; torch and ONNX Runtime latencies unchanged)."""
_M_ARENA_MAX = -8  # glibc's mallopt parameter number


def _limit_malloc_arenas() -> None:
    """``mallopt(M_ARENA_MAX, MALLOC_ARENAS)`` unless ``MALLOC_ARENA_MAX`` is set: it applies to threads that have
    not allocated yet (in ``bcssn-sim serve`` that is all but the main thread when the server starts)."""
    mallopt = getattr(_LIBC, "mallopt", None)
    if mallopt is not None and "MALLOC_ARENA_MAX" not in os.environ:
        mallopt(_M_ARENA_MAX, MALLOC_ARENAS)


def _malloc_trim() -> None:
    """glibc's ``malloc_trim(0)``: free pages of every arena back to the system (no-op without glibc)."""
    trim = getattr(_LIBC, "malloc_trim", None)
    if trim is not None:
        trim(0)
