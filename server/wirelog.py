"""The wire log: every hello, map, observation, action, refusal and episode end of a session, exactly as the
codec's bytes, with the time each was received (or sent), one file per world and episode.

Why this format and not Arrow or zarr: a session is a stream of messages of very different sizes (a map of
hundreds of kB once, then observations of a few kB), written by a process that may be killed at any moment.
An append-only file of length-prefixed, checksummed records is written with one ``write`` per record and
needs no index, no footer and no rewrite; a file cut at any byte (a crash, a full disk) is read up to its last
complete record, and a reader can follow it while it grows. The payloads are the codec's bytes unchanged
(zlib-compressed where that is smaller, which a flag says), so what is read back is what crossed the wire.

Layout (integers little-endian)::

    file    := MAGIC record*                     the first record is the HEADER (JSON: versions, planner, ids)
    record  := u32 n | u8 kind | f64 time_s | n bytes | u32 crc32(kind .. payload)
    kind    := RecordKind | COMPRESSED (0x80: the n bytes are zlib of the payload)

``time_s`` is Unix time: when the server's Zenoh callback received the message, or when the server handed the
reply to its outbox. Files: ``DIR/<world>/ep<episode>.bcwl`` (``-2``, ``-3`` where a file of that name was
there before this session). Each file begins with its header, then the world's latest hello, then the map (a
map sent as ``same_map_as`` is preceded by the full map it names, kind MAP_SOURCE), so an episode's file
can be re-planned alone. This module imports neither Zenoh nor torch: ``replan`` and ``eval --from-log``
read logs with it.
"""

from __future__ import annotations

import json
import logging
import queue
import struct
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import IntEnum
from importlib import metadata
from pathlib import Path
from typing import Any

from unity_protocol.codec import decode
from unity_protocol.messages import (
    Action,
    EpisodeEnd,
    ErrorMessage,
    MapMessage,
    Message,
    Observation,
    WorldHello,
)
from unity_protocol.version import PROTOCOL_VERSION

log = logging.getLogger(__name__)

MAGIC = b"BCWL\x00\x01"
FORMAT = "bcssn-wirelog/1"
SUFFIX = ".bcwl"
_PREFIX = struct.Struct("<IBd")
_CRC = struct.Struct("<I")
COMPRESSED = 0x80
MAX_RECORD_BYTES = 64 * 1024 * 1024
"""A length beyond this is not a record (a cut or a corrupt length field): reading stops there."""
MAX_OPEN_FILES = 256
"""Episode files kept open at once; the least recently written one is closed beyond it (and reopened to append)."""
HASHED_MAPS_KEPT = 4
"""Full maps kept per world for the ``same_map_as`` references of its later episodes (as the server keeps)."""
MAX_PENDING = 4096


class RecordKind(IntEnum):
    HEADER = 1
    HELLO = 2
    MAP = 3
    MAP_SOURCE = 4  # the full map an episode's ``same_map_as`` names, copied from an earlier episode's file
    OBSERVATION = 5
    ACTION = 6
    ERROR = 7
    EPISODE_END = 8


_KIND_OF: dict[type[Message], RecordKind] = {
    WorldHello: RecordKind.HELLO,
    MapMessage: RecordKind.MAP,
    Observation: RecordKind.OBSERVATION,
    Action: RecordKind.ACTION,
    ErrorMessage: RecordKind.ERROR,
    EpisodeEnd: RecordKind.EPISODE_END,
}


def encode_record(kind: RecordKind, time_s: float, payload: bytes, compress: bool = True) -> bytes:
    """One record's bytes; the payload zlib-compressed (level 1) where that makes it smaller."""
    flag, stored = int(kind), payload
    if compress and len(payload) > 256:
        packed = zlib.compress(payload, 1)
        if len(packed) < len(payload):
            flag, stored = flag | COMPRESSED, packed
    prefix = _PREFIX.pack(len(stored), flag, time_s)
    return prefix + stored + _CRC.pack(zlib.crc32(stored, zlib.crc32(prefix[4:])))


@dataclass(frozen=True)
class Record:
    kind: RecordKind
    time_s: float
    payload: bytes  # the codec's bytes (decompressed), or the header's JSON

    def message(self) -> Message:
        return decode(self.payload, max_bytes=MAX_RECORD_BYTES)


@dataclass
class LogFile:
    """One file read back: its header, its complete records, and how many bytes at its end were not a
    complete record (a cut or a crash; 0 for a file closed cleanly)."""

    path: Path
    header: dict[str, Any]
    records: list[Record]
    torn_bytes: int = 0

    def of_kind(self, *kinds: RecordKind) -> list[Record]:
        return [r for r in self.records if r.kind in kinds]


class WireLogError(ValueError):
    """Not a wire log (no magic, no header)."""


def iter_records(data: bytes) -> Iterator[tuple[Record, int]]:
    """The complete records of a log's bytes (after MAGIC) and the offset after each; stops at the first one that
    is cut short or fails its checksum."""
    offset = len(MAGIC)
    end = len(data)
    while offset + _PREFIX.size <= end:
        length, flag, time_s = _PREFIX.unpack_from(data, offset)
        stop = offset + _PREFIX.size + length + _CRC.size
        if length > MAX_RECORD_BYTES or stop > end:
            return
        stored = data[offset + _PREFIX.size : stop - _CRC.size]
        (crc,) = _CRC.unpack_from(data, stop - _CRC.size)
        if crc != zlib.crc32(stored, zlib.crc32(data[offset + 4 : offset + _PREFIX.size])):
            return
        try:
            kind = RecordKind(flag & ~COMPRESSED)
            payload = zlib.decompress(stored) if flag & COMPRESSED else bytes(stored)
        except (ValueError, zlib.error):
            return
        yield Record(kind, time_s, payload), stop
        offset = stop


def read_log(path: Path | str) -> LogFile:
    """A log file up to its last complete record; WireLogError when it does not begin with MAGIC and a header."""
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise WireLogError(f"{path}: not a bcssn-sim wire log (no {MAGIC!r} magic)")
    records, complete = [], len(MAGIC)
    for record, complete in iter_records(data):  # noqa: B007 (complete: the offset after the last one)
        records.append(record)
    if not records or records[0].kind != RecordKind.HEADER:
        raise WireLogError(f"{path}: no header record (the file was cut before its first record ended)")
    header = json.loads(records[0].payload)
    return LogFile(path, header, records[1:], torn_bytes=len(data) - complete)


def log_files(path: Path | str) -> list[Path]:
    """``path`` itself, or every ``*.bcwl`` under a directory (sorted)."""
    path = Path(path)
    if path.is_dir():
        return sorted(path.rglob(f"*{SUFFIX}"))
    return [path]


@dataclass(frozen=True)
class LoggedStep:
    """An observation the server answered, with the answer it sent (an Action, or an ErrorMessage)."""

    observation: Observation
    received_s: float
    answer: Action | ErrorMessage
    answer_bytes: bytes
    sent_s: float


@dataclass
class LoggedEpisode:
    """One world's episode as the server saw it."""

    path: Path
    header: dict[str, Any]
    hello: WorldHello | None
    map_message: MapMessage | None  # the full map (a same_map_as reference resolved through its MAP_SOURCE)
    steps: list[LoggedStep]
    end: EpisodeEnd | None
    torn_bytes: int = 0
    observations_unanswered: int = 0  # streaming: observations the server never planned (a later one won)

    @property
    def world_id(self) -> str:
        return str(self.header["world_id"])

    @property
    def episode_id(self) -> int:
        return int(self.header["episode_id"])

    @property
    def scenario(self) -> str | None:
        return None if self.map_message is None else self.map_message.scenario

    @property
    def seed(self) -> int | None:
        return None if self.map_message is None else self.map_message.seed


def read_episode(path: Path | str) -> LoggedEpisode:
    """A log file as one episode: its hello, its map, its answered steps in order, its end."""
    logged = read_log(path)
    hello: WorldHello | None = None
    map_message: MapMessage | None = None
    sources: dict[str, MapMessage] = {}
    observations: dict[int, tuple[Observation, float]] = {}
    steps: list[LoggedStep] = []
    end: EpisodeEnd | None = None
    received = 0
    for record in logged.records:
        message = record.message()
        if isinstance(message, WorldHello):
            hello = message
        elif isinstance(message, MapMessage):
            if record.kind == RecordKind.MAP_SOURCE:
                sources[message.map_hash or ""] = message
            elif message.same_map_as is not None and message.same_map_as in sources:
                full = sources[message.same_map_as]
                map_message = message.model_copy(
                    update={
                        "lanes": full.lanes,
                        "crosswalks": full.crosswalks,
                        "route": full.route,
                        "same_map_as": None,
                        "map_hash": full.map_hash,
                    }
                )
            else:
                map_message = message
        elif isinstance(message, Observation):
            observations[message.step] = (message, record.time_s)
            received += 1
        elif isinstance(message, Action | ErrorMessage):
            step = message.step
            if step is None or step not in observations:
                continue  # a refusal of something other than a step (a map, a hello)
            observation, received_s = observations.pop(step)
            steps.append(LoggedStep(observation, received_s, message, record.payload, record.time_s))
        elif isinstance(message, EpisodeEnd):
            end = message
    return LoggedEpisode(
        logged.path,
        logged.header,
        hello,
        map_message,
        steps,
        end,
        torn_bytes=logged.torn_bytes,
        observations_unanswered=received - len(steps),
    )


def read_episodes(path: Path | str) -> list[LoggedEpisode]:
    """Every episode of a log file or directory, ordered by world and episode id."""
    episodes = [read_episode(p) for p in log_files(path)]
    return sorted(episodes, key=lambda e: (e.world_id, e.episode_id, str(e.path)))


# ----- versions -----------------------------------------------------------------------------------


def package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def software_versions() -> dict[str, str | None]:
    """What the server's answers depend on besides the planner's weights: our package and protocol, and the
    backends a network planner runs on (read from the installed distributions, nothing imported)."""
    from model.planners.base import PLANNER_API_VERSION

    return {
        "bcssn_sim": package_version("bcssn-sim"),
        "protocol": PROTOCOL_VERSION,
        "planner_api": PLANNER_API_VERSION,
        "onnxruntime": package_version("onnxruntime"),
        "torch": package_version("torch"),
        "numpy": package_version("numpy"),
    }


def planner_identity(
    planner: object, spec: str, checkpoint: Path | None, safety: bool, runtime: Any = None
) -> dict[str, Any]:
    """The planner as a log header names it: its name, how it was asked for, the weights it loaded (path and
    SHA-256 of weights and config) and how it ran (``runtime``: a PlannerRuntime, or None)."""
    from model.files import CheckpointDigests

    loaded = getattr(planner, "inner", planner)  # a safety layer's inner planner holds the weights
    weights = getattr(loaded, "checkpoint", None) or getattr(loaded, "path", None) or checkpoint
    weights_path = Path(weights) if isinstance(weights, str | Path) else None
    digests = CheckpointDigests.of(weights_path)
    return {
        "name": getattr(planner, "name", spec),
        "spec": spec,
        "checkpoint": None if weights_path is None else str(weights_path),
        "checkpoint_sha256": digests.weights,
        "checkpoint_config_sha256": digests.config,
        "safety": safety,
        "backend": getattr(loaded, "backend", None),
        "runtime": None if runtime is None else runtime.model_dump(mode="json", exclude={"cache_dir"}),
    }


def version_differences(logged: dict[str, Any], now: dict[str, Any], planner_now: dict[str, Any]) -> list[str]:
    """What differs between a log's header and this process (software versions, the planner's weights and
    runtime): one line each, so that a replay that does not reproduce says why it might not."""
    lines = []
    for name, value in now.items():
        was = logged.get("software", {}).get(name)
        if was != value:
            lines.append(f"{name}: logged {was}, now {value}")
    planner = logged.get("planner", {})
    if planner.get("name") != planner_now.get("name"):  # another planner: its weights are not a mismatch
        return lines
    for name in ("checkpoint_sha256", "checkpoint_config_sha256", "backend", "runtime"):
        if planner.get(name) != planner_now.get(name):
            lines.append(f"planner {name}: logged {planner.get(name)}, now {planner_now.get(name)}")
    return lines


# ----- writing --------------------------------------------------------------------------------------


def _safe_part(text: str) -> str:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in text)
    return ("_" + safe[1:]) if safe.startswith(".") else safe or "_"


@dataclass
class _WorldFiles:
    hello: tuple[bytes, float] | None = None
    maps: OrderedDict[str, tuple[bytes, float]] = field(default_factory=OrderedDict)  # map_hash -> full map
    episode: int | None = None  # the episode whose file is open


class WireLogWriter:
    """Writes a server's session under ``directory``: ``record`` is called from the server's loop with each
    message it received (after decoding it) or sent, and only queues; one thread writes (and compresses), one
    ``write`` and ``flush`` per record, so a crash loses at most what was still queued. ``close`` writes what
    is queued and closes every file."""

    def __init__(self, directory: Path | str, session: dict[str, Any]) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.session = {"format": FORMAT, **session}
        self.records_written = 0
        self.bytes_written = 0
        self.paths: dict[tuple[str, int], Path] = {}
        self._worlds: dict[str, _WorldFiles] = {}
        self._open: OrderedDict[tuple[str, int], Any] = OrderedDict()
        self._queue: queue.Queue[tuple[str, int | None, RecordKind, bytes, float, Message] | None] = queue.Queue(
            MAX_PENDING
        )
        self._closed = False
        self._thread = threading.Thread(target=self._work, name="bcssn-wirelog", daemon=True)
        self._thread.start()

    def record(self, world_id: str, message: Message, payload: bytes, time_s: float | None = None) -> None:
        """One message of ``world_id`` as its codec bytes; ``time_s``: when it was received or sent (now)."""
        if self._closed:
            return
        kind = _KIND_OF.get(type(message))
        if kind is None:
            return
        episode = getattr(message, "episode_id", None)
        self._queue.put((world_id, episode, kind, payload, time.time() if time_s is None else time_s, message))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join()
        for handle in self._open.values():
            handle.close()
        self._open.clear()

    def __enter__(self) -> WireLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # the writer thread ---------------------------------------------------------------------------------
    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self._write(*item)
            except Exception:  # a full disk must not stop the server: said once per failure, the rest goes on
                log.exception("wire log under %s: a record could not be written", self.directory)

    def _write(
        self, world_id: str, episode: int | None, kind: RecordKind, payload: bytes, time_s: float, message: Message
    ) -> None:
        world = self._worlds.setdefault(world_id, _WorldFiles())
        if kind == RecordKind.HELLO:
            world.hello = (payload, time_s)
            return
        if episode is None:
            episode = world.episode  # a refusal without an episode belongs to the one being driven
            if episode is None:
                return
        if kind == RecordKind.MAP:
            assert isinstance(message, MapMessage)
            if world.episode is not None and world.episode != episode:
                self._close_file((world_id, world.episode))
            handle = self._file(world_id, episode, world)
            if message.same_map_as is not None and message.same_map_as in world.maps:
                source, source_s = world.maps[message.same_map_as]
                self._append(handle, RecordKind.MAP_SOURCE, source_s, source)
            if message.map_hash is not None:
                world.maps[message.map_hash] = (payload, time_s)
                world.maps.move_to_end(message.map_hash)
                while len(world.maps) > HASHED_MAPS_KEPT:
                    world.maps.popitem(last=False)
        else:
            handle = self._file(world_id, episode, world)
        self._append(handle, kind, time_s, payload)
        if kind == RecordKind.EPISODE_END:
            self._close_file((world_id, episode))
            if world.episode == episode:
                world.episode = None

    def _file(self, world_id: str, episode: int, world: _WorldFiles) -> Any:
        key = (world_id, episode)
        handle = self._open.get(key)
        if handle is not None:
            self._open.move_to_end(key)
            return handle
        world.episode = episode
        path = self.paths.get(key)
        if path is not None:  # closed to bound the open files, or after its end: go on appending
            handle = path.open("ab")
        else:
            path = self._new_path(world_id, episode)
            self.paths[key] = path
            handle = path.open("xb")
            header = {**self.session, "world_id": world_id, "episode_id": episode, "created_unix_s": time.time()}
            handle.write(MAGIC)
            self._append(handle, RecordKind.HEADER, time.time(), json.dumps(header).encode())
            if world.hello is not None:
                self._append(handle, RecordKind.HELLO, world.hello[1], world.hello[0])
        self._open[key] = handle
        while len(self._open) > MAX_OPEN_FILES:
            _, oldest = self._open.popitem(last=False)
            oldest.close()
        return handle

    def _new_path(self, world_id: str, episode: int) -> Path:
        folder = self.directory / _safe_part(world_id)
        folder.mkdir(parents=True, exist_ok=True)
        path, copy = folder / f"ep{episode:06d}{SUFFIX}", 1
        while path.exists():
            copy += 1
            path = folder / f"ep{episode:06d}-{copy}{SUFFIX}"
        return path

    def _append(self, handle: Any, kind: RecordKind, time_s: float, payload: bytes) -> None:
        data = encode_record(kind, time_s, payload)
        handle.write(data)
        handle.flush()
        self.records_written += 1
        self.bytes_written += len(data)

    def _close_file(self, key: tuple[str, int]) -> None:
        handle = self._open.pop(key, None)
        if handle is not None:
            handle.close()


def wire_log_session(planner: object, settings: Any, runtime: Any = None) -> dict[str, Any]:
    """The header every file of a server's log starts with: the software's versions, the planner (``settings``:
    the server's ServerSettings) and how it ran."""
    return {
        "software": software_versions(),
        "server_id": settings.server_id,
        "planner": planner_identity(planner, settings.planner, settings.checkpoint, settings.safety, runtime),
    }
