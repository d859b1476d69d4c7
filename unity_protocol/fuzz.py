"""Malformed messages by category, seeded: what the server's fuzz test and ``bench/fuzz_server.py`` send.

Each case is (category, leaf, world id in the key, payload). Every one of them is something a receiver
must refuse with a typed ErrorMessage: none is a valid message for the key it is sent on.
"""

import json
import random
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from unity_protocol import keys
from unity_protocol.codec import MAGIC, decode, decode_batch_reply, encode
from unity_protocol.golden import batch_golden_messages
from unity_protocol.messages import EgoState, Message, Observation, ObservationBatch

_Case = Callable[[random.Random, str], bytes]


@dataclass(frozen=True)
class FuzzCase:
    category: str
    leaf: str  # hello | map | step | episode | info | batch
    world_id: str  # the id in the key (may be invalid on purpose); a batch's pool id
    payload: bytes

    def key(self, server_id: str) -> str:
        """Where the case goes: the shared info key; a batch on the server's own pool key (pools are server-scoped
        only); anything else on the world's unscoped key."""
        if self.leaf == "info":
            return keys.SERVER_INFO
        if self.leaf == "batch":
            return keys.batch(self.world_id, server_id)
        return keys.scoped(self.world_id, None, self.leaf)

    def decode_reply(self, payload: bytes) -> Message:
        """The answer, as the sender of such a message reads it (a batch is answered by a batch or a refusal)."""
        return decode_batch_reply(payload) if self.leaf == "batch" else decode(payload)


def frame(header: object, tail: bytes = b"") -> bytes:
    """Wire bytes around any JSON header (or raw header bytes)."""
    text = header if isinstance(header, bytes) else json.dumps(header).encode()
    return struct.pack("<4sI", MAGIC, len(text)) + text + tail


def valid_observation(world_id: str, step: int = 0) -> dict:
    """The header of a valid observation, to be broken one way at a time."""
    obs = Observation(
        world_id=world_id,
        episode_id=0,
        step=step,
        sim_time_s=0.1 * step,
        ego=EgoState(x_m=1.0, y_m=0.0, yaw_rad=0.0, vx_mps=5.0, vy_mps=0.0),
    )
    return json.loads(encode(obs)[8:].decode())


def _with_body(rng: random.Random, world_id: str, changes: dict[str, object]) -> bytes:
    header = valid_observation(world_id, rng.randrange(100))
    header["body"].update(changes)
    return frame(header)


def _framing(rng: random.Random, world_id: str) -> bytes:
    choices = [
        lambda: bytes(rng.randrange(256) for _ in range(rng.randrange(0, 64))),
        lambda: MAGIC[: rng.randrange(4)],
        lambda: b"XXXX" + struct.pack("<I", 2) + b"{}",
        lambda: struct.pack("<4sI", MAGIC, rng.randrange(1000, 2**32)) + b"{}",
        lambda: frame(b"\xff\xfe" + bytes(rng.randrange(256) for _ in range(20))),
        lambda: frame(b"{" * rng.randrange(1, 5)),
    ]
    return rng.choice(choices)()


def _json(rng: random.Random, world_id: str) -> bytes:
    depth = rng.choice([33, 200, 1000, 5000, 100_000])
    choices = [
        lambda: frame(b'{"type": "observation", "body": ' + b"[" * depth + b"]" * depth + b', "arrays": []}'),
        lambda: frame(
            b'{"type": "observation", "body": {"step": ' + b"9" * rng.choice([25, 5000, 20000]) + b'}, "arrays": []}'
        ),
        lambda: frame(b'{"type": "observation", "body": {"sim_time_s": NaN}, "arrays": []}'),
        lambda: frame(b'{"type": "observation", "body": {"sim_time_s": Infinity}, "arrays": []}'),
        lambda: frame(b"[1, 2, 3]"),
        lambda: frame(b'"just a string"'),
    ]
    return rng.choice(choices)()


def _header(rng: random.Random, world_id: str) -> bytes:
    header = valid_observation(world_id)
    choices = [
        lambda: frame({**header, "extra": 1}),
        lambda: frame({k: v for k, v in header.items() if k != "arrays"}),
        lambda: frame({**header, "body": {**header["body"], "kind": "map"}}),
        lambda: frame({**header, "type": rng.choice(["teleport", 7, None, "observation "])}),
        lambda: frame({**header, "body": rng.choice([[], "body", 3, None])}),
        lambda: frame({**header, "arrays": rng.choice([{}, "x", 5])}),
    ]
    return rng.choice(choices)()


def _version(rng: random.Random, world_id: str) -> bytes:
    version = rng.choice(
        ["01.0.0", "1.0", "1.0.0.0", "١.٠.٠", "2.0.0", "0.9.0", "v1.0.0", 1, None, "1.0.0-rc1", "1." + "0" * 40 + ".0"]
    )
    return _with_body(rng, world_id, {"protocol_version": version})


def _arrays(rng: random.Random, world_id: str) -> bytes:
    header = valid_observation(world_id)
    header["body"]["raster"] = {"$array": 0}
    nbytes = 224 * 224 * 5 * 4
    good = {"dtype": "float32", "shape": [224, 224, 5], "offset": 0, "nbytes": nbytes}
    entries = [
        {**good, "nbytes": float(nbytes)},
        {**good, "offset": "0"},
        {**good, "extra": 1},
        {k: v for k, v in good.items() if k != "offset"},
        {**good, "dtype": "float64"},
        {**good, "shape": [2**40, 2**40, 5]},
        {**good, "shape": [True, 224, 5]},
        {**good, "shape": [224, 224, 5, 1, 1]},
    ]
    choices = [
        lambda: frame({**header, "arrays": [rng.choice(entries)]}, b"\x00" * 16),
        lambda: frame({**header, "arrays": [good]}, b"\x00" * (nbytes + rng.randrange(1, 9))),
        lambda: frame(
            {**header, "arrays": [{"dtype": "uint8", "shape": [4], "offset": 0, "nbytes": 4}] * 2}, b"\x00" * 4
        ),
        lambda: frame({**header, "arrays": [{"dtype": "uint8", "shape": [0], "offset": 0, "nbytes": 0}] * 100_000}),
        lambda: frame({**header, "arrays": [{"dtype": "uint8", "shape": [1], "offset": 0, "nbytes": 1}]}, b"\x00"),
    ]
    return rng.choice(choices)()


def _values(rng: random.Random, world_id: str) -> bytes:
    ego = valid_observation(world_id)["body"]["ego"]
    changes: dict[str, object] = rng.choice(
        [
            {"step": True},
            {"step": -1},
            {"step": 2**40},
            {"step": 1.5},
            {"sim_time_s": "1.0"},
            {"sim_time_s": -1.0},
            {"episode_id": "0"},
            {"ego": {**ego, "x_m": 1e300}},
            {"ego": {**ego, "x_m": {"$array": 0}}},
            {"ego": {**ego, "vx_mps": 1e5}},
            {"ego": {**ego, "yaw_rad": True}},
            {"agents": [{"track_id": 0}] * 600},
            {"agents": "none"},
            {"teleport": True},
            {"ego": None},
            {"sim_time_s": 10**30},
        ]
    )
    return _with_body(rng, world_id, changes)


def _identity(rng: random.Random, world_id: str) -> bytes:
    return _with_body(rng, world_id, {"world_id": rng.choice(["", "x" * 65, "a b", "a/b", "*", "other-world", 7])})


_BIG = "<a 5000-digit number>"


def _valid_batch(pool_id: str) -> tuple[dict, bytes]:
    """The header and array bytes of a valid two-world ObservationBatch of ``pool_id`` (the golden one's worlds,
    renamed): its worlds never said hello in that pool, so even unbroken it plans nothing."""
    golden = batch_golden_messages()["observation_batch"]
    assert isinstance(golden, ObservationBatch)
    worlds = [w.model_copy(update={"world_id": f"{pool_id}-{i}"}) for i, w in enumerate(golden.worlds)]
    wire = encode(golden.model_copy(update={"pool_id": pool_id, "worlds": worlds}))
    (length,) = struct.unpack_from("<I", wire, 4)
    return json.loads(wire[8 : 8 + length].decode()), wire[8 + length :]


def _batch(rng: random.Random, pool_id: str) -> bytes:
    header, tail = _valid_batch(pool_id)
    body, arrays = header["body"], header["arrays"]
    first = body["worlds"][0]
    nan_row = struct.pack("<d", float("nan")) + tail[8:]
    changes: list[Callable[[], None]] = [
        lambda: first.update(agent_count=rng.choice([-1, 10**6, "2", True, 2.5, _BIG])),
        lambda: first.update(world_id=rng.choice(["", "*", "a/b", "x" * 65, 7])),
        lambda: first["ego"].update(x_m=rng.choice([1e300, "1", None, _BIG])),
        lambda: first.update(step=rng.choice([-1, 2**40, True])),
        lambda: body.update(worlds=[]),
        lambda: body.update(worlds=[first] * 300),
        lambda: body.update(worlds=[first, first]),
        lambda: body.update(pool_id=rng.choice(["other", "", "a/b"])),
        lambda: body.update(agent_boxes=rng.choice([None, [1.0] * 7, {"$array": 99}])),
        lambda: arrays[0].update(dtype=rng.choice(["float32", "int64", "float16"])),
        lambda: arrays[0].update(shape=rng.choice([[2, 6], [3, 7], [2**31, 7], [-2, 7]])),
        lambda: arrays[0].update(nbytes=arrays[0]["nbytes"] + rng.choice([-8, 8, 10**12])),
        lambda: arrays.pop(),
        lambda: body.update(extra=1),
    ]
    if rng.random() < 0.25:
        return frame(header, nan_row)  # a NaN in the first agent's x
    rng.choice(changes)()
    # a 5,000-digit number is written into the text: Python's own JSON refuses to write one
    return frame(json.dumps(header).replace(json.dumps(_BIG), "9" * 5000).encode(), tail)


CATEGORIES: dict[str, _Case] = {
    "framing": _framing,
    "json": _json,
    "header": _header,
    "version": _version,
    "arrays": _arrays,
    "values": _values,
    "identity": _identity,
    "batch": _batch,
}
LEAVES = ("hello", "map", "step", "episode", "info")
CATEGORY_LEAVES = {"batch": ("batch",)}
"""Categories sent to their own leaves only (a batch means nothing on another key); the others go to any of LEAVES."""


def cases(count_per_category: int, world_id: str, seed: int = 0) -> Iterator[FuzzCase]:
    """``count_per_category`` cases of each category, interleaved, each on a random leaf; reproducible from ``seed``."""
    rng = random.Random(seed)
    for _ in range(count_per_category):
        for name, make in CATEGORIES.items():
            yield FuzzCase(name, rng.choice(CATEGORY_LEAVES.get(name, LEAVES)), world_id, make(rng, world_id))
