"""Framing of every message: a small JSON header plus raw little-endian array bytes.

Layout (all integers little-endian)::

    offset 0   4 bytes   magic b"BCSN"
    offset 4   u32       H = length of the header in bytes
    offset 8   H bytes   UTF-8 JSON: {"type": kind, "body": {...}, "arrays": [{"dtype","shape","offset","nbytes"}]}
    offset 8+H           array bytes, concatenated; "offset" counts from here

Inside "body" an array-valued field is replaced by {"$array": i}, an index into "arrays".
No base64, no pickle: a C# reader parses the JSON and slices the tail.
"""

import hashlib
import json
import math
import struct
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import Field, TypeAdapter, ValidationError

from unity_protocol.arrays import FROM_WIRE, WIRE_DTYPES, wire_dtype_name
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import (
    AGENT_COLUMNS,
    AGENT_LABEL_CODES,
    EXCLUSIVE_LOW_COLUMNS,
    IGNORE_UNKNOWN_FIELDS,
    MAX_AGENTS,
    MAX_BATCH_WORLDS,
    ActionBatch,
    AnyMessage,
    BatchObservation,
    ErrorMessage,
    MapMessage,
    Message,
    WorldId,
)
from unity_protocol.version import check_compatible

MAGIC = b"BCSN"
PREAMBLE = struct.Struct("<4sI")
DEFAULT_MAX_MESSAGE_BYTES = 8 * 1024 * 1024
_ADAPTER: TypeAdapter[Message] = TypeAdapter(AnyMessage)
_BATCH_REPLY_ADAPTER: TypeAdapter[Message] = TypeAdapter(
    Annotated[ActionBatch | ErrorMessage, Field(discriminator="kind")]
)


def encode(message: Message) -> bytes:
    """Serialise a message to wire bytes."""
    blobs: list[np.ndarray] = []
    body = _extract_arrays(message.model_dump(mode="python", exclude_none=True, exclude={"kind"}), blobs)
    table, offset = [], 0
    for blob in blobs:
        table.append(
            {"dtype": wire_dtype_name(blob.dtype), "shape": list(blob.shape), "offset": offset, "nbytes": blob.nbytes}
        )
        offset += blob.nbytes
    header = json.dumps(
        {"type": message.kind, "body": body, "arrays": table},
        separators=(",", ":"),
        allow_nan=False,
        default=_json_default,
    ).encode()
    parts = [PREAMBLE.pack(MAGIC, len(header)), header]
    parts.extend(np.ascontiguousarray(b, dtype=b.dtype.newbyteorder("<")).tobytes() for b in blobs)
    return b"".join(parts)


def map_content_hash(message: MapMessage) -> str:
    """The digest a MapMessage's ``map_hash`` carries: BLAKE2b-128 (hex) of ``map_canonical_text``, so two episodes
    on one road network share it whatever their ids, scenario or seed."""
    return hashlib.blake2b(map_canonical_text(message).encode(), digest_size=16).hexdigest()


def map_canonical_text(message: MapMessage) -> str:
    """The map's roads as the digest reads them: compact JSON (no spaces) of ``lanes``, ``crosswalks`` and ``route``
    in that order, each lane's fields in the schema's order with every field present (defaults filled in, so a
    sender that leaves one out hashes the same text), numbers as shortest round-trip decimals that keep a ``.0``
    (``13.9``, ``0.0``, ``-0.0``) with exponents written ``1e-6`` below 1e-5 (serde_json's form). The golden
    vector ``golden/map_hash.json`` holds a map as a sender may write it, this text and its digest."""
    return message.model_dump_json(include={"lanes", "crosswalks", "route"})


def decode(data: bytes | bytearray | memoryview, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Message:
    """Parse wire bytes into a message; every failure is a ProtocolError with a code and, when known, a field.

    Everything is bounded before it is trusted: the size, the JSON's nesting depth and integer lengths,
    the arrays table (exact keys, integers, contiguous, no trailing bytes, each array referenced once).
    """
    return _decode_with(data, max_bytes, _ADAPTER)


def decode_batch_reply(
    data: bytes | bytearray | memoryview, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
) -> ActionBatch | ErrorMessage:
    """A server's reply to an ObservationBatch: its ActionBatch, or the ErrorMessage refusing the whole batch."""
    reply = _decode_with(data, max_bytes, _BATCH_REPLY_ADAPTER)
    assert isinstance(reply, ActionBatch | ErrorMessage)  # the adapter's union
    return reply


def _decode_with(data: bytes | bytearray | memoryview, max_bytes: int, adapter: TypeAdapter) -> Message:
    header, tail = _framed(data, max_bytes)
    try:
        return _decode_header(header, tail, adapter)
    except ProtocolError as exc:  # the header travels with the refusal: whoever answers it need not parse it again
        exc.header = header
        raise


def _framed(data: bytes | bytearray | memoryview, max_bytes: int) -> tuple[dict[str, Any], memoryview]:
    view = memoryview(data)
    if len(view) > max_bytes:
        raise ProtocolError(ErrorCode.OVERSIZED, f"message of {len(view)} bytes exceeds the limit of {max_bytes}")
    return _split(view)


def _decode_header(header: dict[str, Any], tail: memoryview, adapter: TypeAdapter) -> Message:
    body, kind, newer_minor = _checked_body(header)
    body = _with_arrays(body, _arrays(header["arrays"], tail))
    body["kind"] = kind
    try:
        return adapter.validate_python(body, context={IGNORE_UNKNOWN_FIELDS: newer_minor, FROM_WIRE: True})
    except ValidationError as exc:
        raise _from_validation_error(exc) from None


def _checked_body(header: dict[str, Any]) -> tuple[dict[str, Any], str, bool]:
    """The header's body and type, checked; and whether the sender speaks a newer minor version."""
    if set(header) != _HEADER_KEYS:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"header keys must be exactly {sorted(_HEADER_KEYS)}, got {sorted(str(k)[:32] for k in header)[:8]}",
            field="header",
        )
    body, kind = header["body"], header["type"]
    if not isinstance(body, dict):
        raise ProtocolError(ErrorCode.MALFORMED, "header has no 'body' object", field="body")
    if not isinstance(kind, str):
        raise ProtocolError(ErrorCode.MALFORMED, "header 'type' is not a string", field="type")
    if "kind" in body:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            "the message type travels once, as the header's 'type'; the body has a 'kind'",
            field="kind",
        )
    if "protocol_version" not in body:
        raise ProtocolError(ErrorCode.INVALID, "missing protocol_version", field="protocol_version")
    return body, kind, check_compatible(body["protocol_version"])


def _with_arrays(body: dict[str, Any], arrays: list[np.ndarray]) -> dict[str, Any]:
    referenced: set[int] = set()
    body = _insert_arrays(body, arrays, referenced, depth=1)
    if len(referenced) != len(arrays):
        unused = sorted(set(range(len(arrays))) - referenced)
        raise ProtocolError(
            ErrorCode.MALFORMED, f"arrays {unused[:8]} are in the table but not referenced", field="arrays"
        )
    return body


@dataclass(frozen=True)
class DecodedBatch:
    """An ObservationBatch decoded world by world: each world's part, or why it is refused (the others stand).
    The agent columns are numpy views of the message's bytes; ``agent_rows[i]`` are world i's rows."""

    pool_id: str
    worlds: list[BatchObservation | ProtocolError]
    agent_rows: list[slice]
    agent_boxes: np.ndarray  # (N, 7) float64, AGENT_COLUMNS
    agent_track_ids: np.ndarray  # (N,) int32
    agent_labels: np.ndarray  # (N,) uint8, indices into AGENT_LABEL_CODES


_BATCH_KEYS = frozenset({"protocol_version", "pool_id", "worlds", "agent_boxes", "agent_track_ids", "agent_labels"})
_BATCH_WORLD: TypeAdapter[BatchObservation] = TypeAdapter(BatchObservation)
_POOL_ID: TypeAdapter[str] = TypeAdapter(WorldId)


def decode_observation_batch(
    data: bytes | bytearray | memoryview, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
) -> DecodedBatch:
    """An ObservationBatch, each world validated alone: a ProtocolError for what spoils the whole batch (framing,
    version, pool id, the columns' dtypes and shapes, an agent count that leaves the rows unassignable), else a
    DecodedBatch whose refused worlds carry their ProtocolError (field ``worlds.{i}...``). No Python call per agent
    or per column value: the columns' bounds and finiteness are checked as arrays."""
    header, tail = _framed(data, max_bytes)
    try:
        return _decode_batch(header, tail)
    except ProtocolError as exc:
        exc.header = header
        raise


def _decode_batch(header: dict[str, Any], tail: memoryview) -> DecodedBatch:
    body, kind, newer_minor = _checked_body(header)
    if kind != "observation_batch":
        raise ProtocolError(ErrorCode.MALFORMED, f"expected observation_batch, got {kind[:40]!r}", field="type")
    unknown = sorted(str(key)[:40] for key in set(body) - _BATCH_KEYS)
    if unknown and not newer_minor:
        raise ProtocolError(ErrorCode.INVALID, "unknown field of an observation_batch", field=unknown[0])
    body = _with_arrays(body, _arrays(header["arrays"], tail, finite=False))  # non-finite rows: their world's refusal
    try:
        pool_id = _POOL_ID.validate_python(body.get("pool_id"))
    except ValidationError as exc:
        raise ProtocolError(ErrorCode.INVALID, f"pool_id: {exc.errors()[0]['msg']}", field="pool_id") from None
    worlds = body.get("worlds")
    if not isinstance(worlds, list) or not 1 <= len(worlds) <= MAX_BATCH_WORLDS:
        raise ProtocolError(ErrorCode.INVALID, f"worlds must be a list of 1 to {MAX_BATCH_WORLDS}", field="worlds")
    counts = [_agent_count(i, world) for i, world in enumerate(worlds)]
    rows = sum(counts)
    boxes = _column(body, "agent_boxes", np.float64, (rows, len(AGENT_COLUMNS)))
    track_ids = _column(body, "agent_track_ids", np.int32, (rows,))
    labels = _column(body, "agent_labels", np.uint8, (rows,))
    bounds = np.cumsum([0, *counts])
    agent_rows = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    agent_errors = _agent_errors(boxes, track_ids, labels, np.repeat(np.arange(len(worlds)), counts))
    seen: set[str] = set()  # world ids so far: a world twice is refused the second time
    decoded = [_batch_world(i, world, agent_errors.get(i), newer_minor, seen) for i, world in enumerate(worlds)]
    return DecodedBatch(pool_id, decoded, agent_rows, boxes, track_ids, labels)


def _batch_world(
    i: int, world: Any, agent_error: ProtocolError | None, newer_minor: bool, seen: set[str]
) -> BatchObservation | ProtocolError:
    """World i's part, or its refusal (carrying the part as its ``header['body']``, for the ids it says)."""
    try:
        part = _BATCH_WORLD.validate_python(world, context={IGNORE_UNKNOWN_FIELDS: newer_minor})
    except ValidationError as exc:
        error = _from_validation_error(exc)
    else:
        if part.world_id in seen:
            error = ProtocolError(ErrorCode.INVALID, "a world twice in one batch", field="world_id")
        elif agent_error is not None:
            error = agent_error
        else:
            seen.add(part.world_id)
            return part
    refused = ProtocolError(error.code, error.message, f"worlds.{i}.{error.field}" if error.field else f"worlds.{i}")
    refused.header = {"body": world} if isinstance(world, dict) else None
    return refused


def _agent_count(i: int, world: Any) -> int:
    """World i's agent count: without it no world's rows can be found, so a bad one refuses the batch."""
    count: Any = world.get("agent_count", 0) if isinstance(world, dict) else None
    if not (_strict_int(count) and 0 <= count <= MAX_AGENTS):
        raise ProtocolError(
            ErrorCode.INVALID, f"agent_count must be an integer in 0..{MAX_AGENTS}", field=f"worlds.{i}.agent_count"
        )
    return count


def _column(body: dict[str, Any], name: str, dtype: type, shape: tuple[int, ...]) -> np.ndarray:
    column = body.get(name)
    if not isinstance(column, np.ndarray) or column.dtype != dtype or column.shape != shape:
        got = f"{column.dtype} {list(column.shape)}" if isinstance(column, np.ndarray) else type(column).__name__
        raise ProtocolError(
            ErrorCode.INVALID, f"{name} must be a {np.dtype(dtype).name} array {list(shape)}, got {got}", field=name
        )
    return column


_LOW = np.array([low for _, low, _ in AGENT_COLUMNS])
_HIGH = np.array([high for _, _, high in AGENT_COLUMNS])
_EXCLUSIVE = np.array([name in EXCLUSIVE_LOW_COLUMNS for name, _, _ in AGENT_COLUMNS])


def _agent_errors(
    boxes: np.ndarray, track_ids: np.ndarray, labels: np.ndarray, world_of_row: np.ndarray
) -> dict[int, ProtocolError]:
    """World index -> the refusal of its agent rows (the first bad value's column), for the worlds with bad rows."""
    finite = np.isfinite(boxes)
    with np.errstate(invalid="ignore"):
        inside = (boxes <= _HIGH) & ((boxes > _LOW) | (~_EXCLUSIVE & (boxes == _LOW)))
    bad = ~(finite & inside)
    bad_row = bad.any(axis=1) | (track_ids < 0) | (labels >= len(AGENT_LABEL_CODES))
    errors: dict[int, ProtocolError] = {}
    for row in np.flatnonzero(bad_row):
        world = int(world_of_row[row])
        if world in errors:
            continue
        if not finite[row].all():
            name = AGENT_COLUMNS[int(np.argmin(finite[row]))][0]
            errors[world] = ProtocolError(
                ErrorCode.NON_FINITE, f"agent {name} is NaN or infinity", field=f"agents.{name}"
            )
        elif bad[row].any():
            name, low, high = AGENT_COLUMNS[int(np.argmax(bad[row]))]
            errors[world] = ProtocolError(
                ErrorCode.INVALID, f"agent {name} outside {low:g}..{high:g}", field=f"agents.{name}"
            )
        else:
            errors[world] = ProtocolError(
                ErrorCode.INVALID,
                f"agent track id must be >= 0 and label below {len(AGENT_LABEL_CODES)}",
                field="agents.track_id" if track_ids[row] < 0 else "agents.label",
            )
    return errors


def peek_header(data: bytes | bytearray | memoryview | None) -> dict[str, Any]:
    """The JSON header without validating the body ({} if the framing is broken): lets a receiver
    address its refusal of an invalid message to the sender's world id."""
    try:
        return _split(memoryview(data or b""))[0]
    except ProtocolError:
        return {}


MAX_JSON_DEPTH = 32
MAX_HEADER_BYTES = 4 * 1024 * 1024  # the mock town's map is 240 kB of JSON
MAX_ARRAYS = 64
MAX_ARRAY_DIMS = 4
_HEADER_KEYS = {"type", "body", "arrays"}
_ARRAY_KEYS = {"dtype", "shape", "offset", "nbytes"}


def _split(view: memoryview) -> tuple[dict[str, Any], memoryview]:
    if len(view) < PREAMBLE.size:
        raise ProtocolError(ErrorCode.MALFORMED, f"message of {len(view)} bytes is shorter than the preamble")
    magic, header_len = PREAMBLE.unpack_from(view)
    if magic != MAGIC:
        raise ProtocolError(ErrorCode.MALFORMED, f"bad magic {bytes(magic)[:4]!r}, expected {MAGIC!r}")
    end = PREAMBLE.size + header_len
    if end > len(view):
        raise ProtocolError(ErrorCode.MALFORMED, f"header length {header_len} runs past the message end")
    if header_len > MAX_HEADER_BYTES:  # parsing holds the GIL: a huge header would stall every world
        raise ProtocolError(
            ErrorCode.OVERSIZED,
            f"JSON header of {header_len} bytes exceeds the limit of "
            f"{MAX_HEADER_BYTES} (large data belongs in the arrays)",
            field="header",
        )
    try:
        header = json.loads(bytes(view[PREAMBLE.size : end]).decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(ErrorCode.MALFORMED, f"header is not JSON: {exc}") from None
    except _NonFinite as exc:
        raise ProtocolError(ErrorCode.NON_FINITE, f"header contains {exc}") from None
    except ValueError:  # Python's own bound on integer literals (4,300 digits); the models bound the rest
        raise ProtocolError(ErrorCode.INVALID, "header holds an integer literal of more than 4,300 digits") from None
    except RecursionError:
        raise ProtocolError(ErrorCode.MALFORMED, f"header is nested deeper than {MAX_JSON_DEPTH} levels") from None
    if not isinstance(header, dict):
        raise ProtocolError(ErrorCode.MALFORMED, "header is not a JSON object")
    return header, view[end:]


class _NonFinite(ValueError):
    pass


def _refuse_constant(name: str) -> float:
    raise _NonFinite(name)


def _strict_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _arrays(table: Any, tail: memoryview, finite: bool = True) -> list[np.ndarray]:
    """The arrays of the table: exact entries, laid out back to back from offset 0 to the end of the message;
    ``finite``: float arrays with NaN or infinity refuse the message (a batch refuses only the world they are in)."""
    if not isinstance(table, list):
        raise ProtocolError(ErrorCode.MALFORMED, "'arrays' is not a list", field="arrays")
    if len(table) > MAX_ARRAYS:
        raise ProtocolError(ErrorCode.MALFORMED, f"{len(table)} arrays; at most {MAX_ARRAYS}", field="arrays")
    arrays, end = [], 0
    for i, entry in enumerate(table):
        dtype, shape = _array_entry(i, entry)
        expected = math.prod(shape) * dtype.itemsize
        offset, nbytes = entry["offset"], entry["nbytes"]
        if nbytes != expected or offset != end or offset + nbytes > len(tail):
            raise ProtocolError(
                ErrorCode.MALFORMED,
                f"array {i}: shape {list(shape)} {entry['dtype']} needs "
                f"{expected} bytes at offset {end}; declared {nbytes} at {offset}, tail has "
                f"{len(tail)}",
                field=f"arrays.{i}",
            )
        array = np.frombuffer(tail[offset : offset + nbytes], dtype=dtype).reshape(shape)
        if finite and dtype.kind == "f" and not np.isfinite(array).all():
            raise ProtocolError(ErrorCode.NON_FINITE, f"array {i} contains NaN or infinity", field=f"arrays.{i}")
        arrays.append(array)
        end = offset + nbytes
    if end != len(tail):
        raise ProtocolError(ErrorCode.MALFORMED, f"{len(tail) - end} bytes after the last array", field="arrays")
    return arrays


def _array_entry(i: int, entry: Any) -> tuple[np.dtype, tuple[int, ...]]:
    if not isinstance(entry, dict) or set(entry) != _ARRAY_KEYS:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"array entry {i} must have exactly the keys {sorted(_ARRAY_KEYS)}",
            field=f"arrays.{i}",
        )
    dtype = WIRE_DTYPES.get(entry["dtype"]) if isinstance(entry["dtype"], str) else None
    shape = entry["shape"]
    if dtype is None:
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"array entry {i}: dtype must be one of {sorted(WIRE_DTYPES)}",
            field=f"arrays.{i}.dtype",
        )
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_ARRAY_DIMS
        or not all(_strict_int(s) and 0 <= s <= MAX_ARRAY_EXTENT for s in shape)
    ):
        raise ProtocolError(
            ErrorCode.MALFORMED,
            f"array entry {i}: shape must be a list of at most {MAX_ARRAY_DIMS} integers in 0..{MAX_ARRAY_EXTENT}",
            field=f"arrays.{i}.shape",
        )
    if not (_strict_int(entry["offset"]) and _strict_int(entry["nbytes"])):
        raise ProtocolError(
            ErrorCode.MALFORMED, f"array entry {i}: offset and nbytes must be integers", field=f"arrays.{i}"
        )
    return dtype, tuple(shape)


MAX_ARRAY_EXTENT = 2**31 - 1


# Plain JSON leaves, passed through without a call per leaf: a message's leaves are most of its nodes (an
# observation has hundreds), and a call each was the codec's main cost on both ends of the wire.
_LEAVES = frozenset({str, int, float, bool, type(None)})


def _extract_arrays(value: Any, blobs: list[np.ndarray]) -> Any:
    if isinstance(value, np.ndarray):
        blobs.append(value)
        return {"$array": len(blobs) - 1}
    if isinstance(value, dict):
        return {k: v if type(v) in _LEAVES else _extract_arrays(v, blobs) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [v if type(v) in _LEAVES else _extract_arrays(v, blobs) for v in value]
    return value


def _insert_arrays(value: Any, arrays: list[np.ndarray], referenced: set[int], depth: int) -> Any:
    """``value`` with each ``{"$array": i}`` replaced by array i; bounds the nesting depth on the way."""
    if depth > MAX_JSON_DEPTH:
        raise ProtocolError(ErrorCode.MALFORMED, f"header is nested deeper than {MAX_JSON_DEPTH} levels")
    if isinstance(value, dict):
        if "$array" in value:
            index = value["$array"]
            if len(value) != 1 or not _strict_int(index) or not 0 <= index < len(arrays) or index in referenced:
                raise ProtocolError(
                    ErrorCode.MALFORMED,
                    f"array reference {str(index)[:20]} is not an unused index into the arrays table",
                    field="arrays",
                )
            referenced.add(index)
            return arrays[index]
        leaf_ok = depth < MAX_JSON_DEPTH  # a leaf one level down is within the bound: no call needed to check it
        return {
            k: v if leaf_ok and type(v) in _LEAVES else _insert_arrays(v, arrays, referenced, depth + 1)
            for k, v in value.items()
        }
    if isinstance(value, list):
        leaf_ok = depth < MAX_JSON_DEPTH
        return [
            v if leaf_ok and type(v) in _LEAVES else _insert_arrays(v, arrays, referenced, depth + 1) for v in value
        ]
    return value


def _json_default(value: Any) -> Any:
    if hasattr(value, "value"):  # enums
        return value.value
    raise TypeError(f"cannot encode {type(value).__name__}")


def _from_validation_error(exc: ValidationError) -> ProtocolError:
    first = exc.errors(include_url=False, include_input=False)[0]
    field = ".".join(str(p) for p in first["loc"] if not (isinstance(p, str) and p in _UNION_TAGS))
    text = first["msg"]
    finite = first["type"] == "finite_number" or "NaN or infinity" in text
    if first["type"] == "union_tag_invalid":
        return ProtocolError(ErrorCode.MALFORMED, f"unknown message type: {text}", field="type")
    return ProtocolError(
        ErrorCode.NON_FINITE if finite else ErrorCode.INVALID,
        f"{text} ({exc.error_count()} error(s))",
        field=field or None,
    )


_UNION_TAGS = {"observation", "map", "hello", "server_info", "action", "episode_end", "error", "action_batch"}
