"""WorldClient: what any world (the mock world, the Unity reference client) runs to talk to a server.

Lockstep: ``step(observation)`` sends the observation as a query and returns the server's Action.
Streaming: ``publish(observation)`` puts it, ``latest_action()`` returns the newest Action received.

Finding a server: the client asks ``bcssn/v1/server/*/info`` for every server on the Zenoh network,
picks the least loaded, and talks to it alone on server-scoped keys (so that one server plans each
step). Where no server answers that (a 1.0 server), it falls back to the unscoped keys.

Faults: when its server does not answer, says it does not know this world, or its liveliness token
goes, the client finds a server again (the same one restarted, or another), repeats the handshake and
the episode's map, and retries, backing off, until ``reconnect_deadline_s`` has passed without an answer.
"""

import hashlib
import logging
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TypeVar

import zenoh

from bridge.session import SharedSession, client_endpoints, open_session
from unity_protocol import Action, EpisodeEnd, ErrorMessage, MapMessage, Observation, ServerInfo, WorldHello, keys
from unity_protocol.codec import decode, encode
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import Message

log = logging.getLogger(__name__)
_Reply = TypeVar("_Reply", bound=Message)


class ServerUnavailable(ConnectionError):
    """No server answered within the client's reconnect deadline."""


@dataclass(frozen=True)
class RetryPolicy:
    """How a client waits for a server: backoff from ``initial_s`` doubling to ``max_s`` between tries,
    until ``deadline_s`` has passed without an answer; a line at most every ``report_every_s``."""

    deadline_s: float = 120.0
    initial_s: float = 0.1
    max_s: float = 2.0
    report_every_s: float = 1.0


class WorldClient:
    """One world's connection to a bcssn-sim server (Zenoh client mode)."""

    def __init__(
        self,
        hello: WorldHello,
        connect: list[str] | None = None,
        query_timeout_s: float = 5.0,
        reconnect_deadline_s: float = 120.0,
        zenoh_config: Path | None = None,
        discovery_timeout_s: float = 1.0,
        shared_session: SharedSession | None = None,
    ) -> None:
        """``shared_session``: use that session (the process's worlds share it; its owner closes it) instead of
        opening one of this client's own."""
        self.hello = hello if hello.instance_id else hello.model_copy(update={"instance_id": uuid.uuid4().hex[:16]})
        self.connect_endpoints = client_endpoints(connect, zenoh_config)
        self.query_timeout_s = query_timeout_s
        self.retry = RetryPolicy(deadline_s=reconnect_deadline_s)
        self.zenoh_config = zenoh_config
        self.discovery_timeout_s = discovery_timeout_s
        self.server_info: ServerInfo | None = None
        self.server_id: str | None = None  # None: the unscoped (1.0) keys
        self.errors: deque[ErrorMessage] = deque(maxlen=1000)  # the latest refusals on the error key
        self.unanswered = 0  # requests that got no reply (and were sent again after a new handshake)
        self._map: MapMessage | None = None
        self._maps_on_server: set[str] = set()  # map_hash values the current server acknowledged since the hello
        self._shared_session = shared_session
        self._session: zenoh.Session | None = None
        self._entities: list = []
        self._latest_action: Action | None = None
        self._server_lost = threading.Event()
        self._lock = threading.Lock()
        self._last_report_s = 0.0

    @property
    def world_id(self) -> str:
        return self.hello.world_id

    def __enter__(self) -> "WorldClient":
        self.connect()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def connect(self) -> ServerInfo:
        """Open the session (retrying until the deadline), hold the liveliness token, find a server, say hello."""
        deadline = time.monotonic() + self.retry.deadline_s
        backoff = self.retry.initial_s
        while self._session is None:
            try:
                self._session = self._open_session()
            except zenoh.ZError as exc:
                if time.monotonic() > deadline:
                    raise ServerUnavailable(
                        f"no Zenoh router at {self.connect_endpoints} for {self.retry.deadline_s:.0f} s: {exc}"
                    ) from exc
                self._report(f"no Zenoh router at {self.connect_endpoints} yet; retrying")
                backoff = self._sleep(backoff)
        try:
            session = self._session
            self._entities = [
                session.liveliness().declare_token(keys.alive(self.world_id)),
                session.declare_subscriber(keys.error(self.world_id), self._on_error),
                session.declare_subscriber(keys.action(self.world_id), self._on_action),
                session.liveliness().declare_subscriber(keys.ALL_SERVERS_ALIVE, self._on_server_liveliness),
            ]
            return self._handshake(deadline)
        except BaseException:  # a refused or unanswered handshake must not leave the session open
            self.close()
            raise

    def send_map(self, road_map: MapMessage) -> None:
        """Send the episode's map and wait for the server's acknowledgement; re-sent after a reconnect.

        A map with a ``map_hash`` that this server already acknowledged (it has the map-reuse capability) goes
        as a ``same_map_as`` reference instead of the whole map; if the server has forgotten it, the whole map
        follows. To a server without the capability the map goes whole and without its hash."""
        self._map = road_map
        self._send_map()

    def _send_map(self) -> None:
        assert self._map is not None
        wire = self._map_on_wire(self._map)
        try:
            self._request("map", wire, ServerInfo)
        except ProtocolError as exc:
            if exc.code != ErrorCode.NO_MAP or wire.same_map_as is None:
                raise
            self._maps_on_server.clear()
            wire = self._map_on_wire(self._map)
            self._request("map", wire, ServerInfo)
        if wire.map_hash is not None:
            self._maps_on_server.add(wire.map_hash)

    def _map_on_wire(self, road_map: MapMessage) -> MapMessage:
        if road_map.map_hash is None:
            return road_map
        if self.server_info is None or "map-reuse" not in self.server_info.capabilities:
            return road_map.model_copy(update={"map_hash": None})  # a 1.1 server would refuse the field
        if road_map.map_hash not in self._maps_on_server:
            return road_map
        return road_map.model_copy(
            update={"lanes": [], "crosswalks": [], "route": [], "map_hash": None, "same_map_as": road_map.map_hash}
        )

    def step(self, observation: Observation) -> Action:
        """Lockstep: the server's Action for this observation. Raises ProtocolError if it was refused."""
        return self._request("step", observation, Action)

    def publish(self, observation: Observation) -> None:
        """Streaming: put the observation; the server plans on the latest one it has."""
        self._require_session().put(keys.observation(self.world_id, self.server_id), encode(observation))

    def latest_action(self) -> Action | None:
        """Streaming: the newest Action received so far (None before the first)."""
        with self._lock:
            return self._latest_action

    def end_episode(self, summary: EpisodeEnd) -> None:
        """Report the episode's metrics; acknowledged, so it is on the server before this returns."""
        self._request("episode", summary, ServerInfo)

    def close(self) -> None:
        for entity in self._entities:
            entity.undeclare()
        self._entities = []
        if self._session is not None and self._shared_session is None:
            self._session.close()
        self._session = None

    def _open_session(self) -> zenoh.Session:
        if self._shared_session is not None:
            return self._shared_session.get()
        return open_session("client", connect=self.connect_endpoints, config_file=self.zenoh_config)

    # finding a server ------------------------------------------------------------------------------
    def _handshake(self, deadline: float) -> ServerInfo:
        backoff = self.retry.initial_s
        while True:
            self._server_lost.clear()
            for server_id in self._candidates():
                reply = self._query_once(keys.hello(self.world_id, server_id), self.hello)
                if isinstance(reply, ServerInfo):
                    self.server_info, self.server_id = reply, server_id
                    self._maps_on_server.clear()  # a hello starts the world afresh on the server
                    log.info("world %s: served by %s", self.world_id, server_id or f"{reply.server_id} (unscoped keys)")
                    return reply
                if isinstance(reply, ErrorMessage):
                    raise ProtocolError(reply.code, reply.message, reply.field)
            if time.monotonic() > deadline:
                raise ServerUnavailable(
                    f"no server at {self.connect_endpoints} answered the handshake for {self.retry.deadline_s:.0f} s"
                )
            self._report("no server answers yet; retrying")
            backoff = self._sleep(backoff)

    def _candidates(self) -> list[str | None]:
        """Servers to try, least loaded first; the unscoped 1.0 keys when none announces itself."""
        infos = []
        for reply in discover_servers(self._require_session(), self.discovery_timeout_s):
            if reply.ok is None:
                log.warning("world %s: error reply to discovery: %s", self.world_id, reply.err.payload.to_bytes()[:200])
                continue
            try:
                message = decode(reply.ok.payload.to_bytes())
            except ProtocolError as exc:
                log.warning("world %s: undecodable server info: %s", self.world_id, exc)
                continue
            if isinstance(message, ServerInfo):
                infos.append(message)
        if not infos:
            return [None]
        # ties broken by a hash of (world, server): worlds that arrive together spread over equally loaded servers,
        # and over servers that withhold their load (no "load" capability) by the hash alone
        return [
            info.server_id for info in sorted(infos, key=lambda i: (_load(i), _rendezvous(self.world_id, i.server_id)))
        ]

    # requests --------------------------------------------------------------------------------------
    def _request(self, leaf: str, message: Message, expected: type[_Reply]) -> _Reply:
        """Query ``leaf``; on silence, a lost server or an unknown-world answer, find a server again, repeat the
        handshake (and map) and retry, until the deadline passes without an answer."""
        deadline = time.monotonic() + self.retry.deadline_s
        while True:
            reply = None if self._server_lost.is_set() else self._query_once(self._key(leaf), message)
            if isinstance(reply, expected):
                return reply
            if reply is None:
                self.unanswered += 1
            if isinstance(reply, ErrorMessage) and not self._recoverable(reply, message):
                raise ProtocolError(reply.code, reply.message, reply.field)
            if time.monotonic() > deadline:
                raise ServerUnavailable(f"no answer on {self._key(leaf)} for {self.retry.deadline_s:.0f} s")
            self._report(
                f"server {self.server_id or '(unscoped)'} "
                f"{'lost this world' if reply is not None else 'is gone or silent'}; finding a server"
            )
            self._handshake(deadline)
            if self._map is not None and leaf != "map":
                self._send_map()

    def _key(self, leaf: str) -> str:
        return keys.scoped(self.world_id, self.server_id, leaf)

    def _recoverable(self, error: ErrorMessage, message: Message) -> bool:
        """A restarted server has forgotten this world (and so its map): that is cured by re-announcing."""
        if error.code == ErrorCode.UNKNOWN_WORLD:
            return True
        if isinstance(message, MapMessage):  # no_map for a map: a same_map_as reference it lacks (send_map's)
            return False
        map_sent = self._map is not None and self._map.episode_id == getattr(message, "episode_id", None)
        return error.code == ErrorCode.NO_MAP and map_sent

    def _query_once(self, key: str, message: Message) -> Message | None:
        reply = self.query(key, encode(message), self.query_timeout_s)
        return None if reply is None else decode(reply)

    @property
    def server_lost(self) -> bool:
        """This world's server's liveliness token went (the next request finds a server again)."""
        return self._server_lost.is_set()

    def query(self, key: str, payload: bytes, timeout_s: float) -> bytes | None:
        """One query on this world's session (a pool's batch, on its pool key): the first reply's bytes, or None
        when none came in ``timeout_s``. No retry: the caller decides what an unanswered query means."""
        for reply in self._require_session().get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            log.warning("world %s: error reply on %s: %s", self.world_id, key, reply.err.payload.to_bytes()[:200])
        return None

    def _require_session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("WorldClient is not connected; call connect() or use it as a context manager")
        return self._session

    def _sleep(self, backoff_s: float) -> float:
        time.sleep(backoff_s)
        return min(backoff_s * 2, self.retry.max_s)

    def _report(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_report_s >= self.retry.report_every_s:
            self._last_report_s = now
            log.warning("world %s: %s", self.world_id, text)

    # Zenoh callbacks: no Zenoh calls in here, only decoding and storing.
    def _on_error(self, sample: zenoh.Sample) -> None:
        message = self._decode_sample(sample)
        if isinstance(message, ErrorMessage):
            with self._lock:
                self.errors.append(message)

    def _on_action(self, sample: zenoh.Sample) -> None:
        message = self._decode_sample(sample)
        if isinstance(message, Action):
            with self._lock:
                self._latest_action = message

    def _on_server_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE and self.server_id is not None:
            try:
                gone = keys.server_id_of(str(sample.key_expr))
            except ValueError:
                return
            if gone == self.server_id:
                self._server_lost.set()

    def _decode_sample(self, sample: zenoh.Sample) -> Message | None:
        try:
            return decode(sample.payload.to_bytes())
        except ProtocolError as exc:  # a broken server message must not kill Zenoh's callback thread
            log.warning("world %s: undecodable message on %s: %s", self.world_id, sample.key_expr, exc)
            return None


def _load(info: ServerInfo) -> int:
    return info.worlds if "load" in info.capabilities else 0


def _rendezvous(world_id: str, server_id: str) -> bytes:
    return hashlib.blake2b(f"{world_id}/{server_id}".encode(), digest_size=8).digest()


def discover_servers(session: zenoh.Session, timeout_s: float) -> "zenoh.Handler":
    """Every server's reply on ``bcssn/v1/server/*/info``: all queryables, not the nearest one, none merged."""
    return session.get(
        keys.ALL_SERVERS_INFO,
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=timeout_s,
    )
