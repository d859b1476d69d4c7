"""The wire contract: codec round trips, golden vectors, typed refusals, schema, keys, versions."""

import json
import struct

import numpy as np
import pytest

from unity_protocol import keys
from unity_protocol.codec import MAGIC, decode, encode, peek_header
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.golden import GOLDEN_DIR, golden_messages
from unity_protocol.schema import SCHEMA_PATH, schema_text
from unity_protocol.version import check_compatible


def frame(header: dict, tail: bytes = b"") -> bytes:
    """Hand-built wire bytes, to test the decoder against input our encoder would never produce
    (an empty arrays table unless the header has one)."""
    text = json.dumps({"arrays": [], **header} if "body" in header else header).encode()
    return struct.pack("<4sI", MAGIC, len(text)) + text + tail


def observation_body(**overrides) -> dict:
    body = {
        "protocol_version": "1.0.0",
        "world_id": "w",
        "episode_id": 0,
        "step": 1,
        "sim_time_s": 0.1,
        "ego": {"x_m": 1.0, "y_m": 2.0, "yaw_rad": 0.0, "vx_mps": 3.0, "vy_mps": 0.0},
    }
    body.update(overrides)
    return body


def raster_frame(dtype: str, shape: list[int], nbytes: int, tail: bytes) -> bytes:
    """An observation whose raster is array 0, described in the arrays table as given, ``tail`` its bytes."""
    return frame(
        {
            "type": "observation",
            "body": observation_body(raster={"$array": 0}),
            "arrays": [{"dtype": dtype, "shape": shape, "offset": 0, "nbytes": nbytes}],
        },
        tail,
    )


@pytest.mark.parametrize("name", sorted(golden_messages()))
def test_golden_vectors_are_what_the_encoder_writes_and_decode_back(name):
    message = golden_messages()[name]
    committed = (GOLDEN_DIR / f"{name}.bin").read_bytes()
    assert encode(message) == committed, f"{name}.bin differs from encode(): the contract changed"
    decoded = decode(committed)
    assert encode(decoded) == committed
    assert type(decoded) is type(message)


def test_arrays_travel_as_raw_little_endian_bytes_not_json():
    raster = np.random.default_rng(0).random((224, 224, 5), dtype=np.float32)
    data = encode(golden_messages()["observation_raster"].model_copy(update={"raster": raster}))
    header = peek_header(data)
    assert header["body"]["raster"] == {"$array": 0}
    assert header["arrays"][0] == {"dtype": "float32", "shape": [224, 224, 5], "offset": 0, "nbytes": raster.nbytes}
    assert data.endswith(raster.astype("<f4").tobytes())
    np.testing.assert_array_equal(decode(data).raster, raster)


@pytest.mark.parametrize(
    ("data", "code", "field"),
    [
        (b"BCS", ErrorCode.MALFORMED, None),
        (b"XXXX\x02\x00\x00\x00{}", ErrorCode.MALFORMED, None),
        (struct.pack("<4sI", MAGIC, 99) + b"{}", ErrorCode.MALFORMED, None),
        (frame({"type": "observation"}), ErrorCode.MALFORMED, "header"),
        (frame({"type": "teleport", "body": observation_body()}), ErrorCode.MALFORMED, "type"),
        (
            frame({"type": "observation", "body": observation_body(protocol_version="2.0.0")}),
            ErrorCode.VERSION_MISMATCH,
            "protocol_version",
        ),
        (frame({"type": "observation", "body": observation_body(step=-1)}), ErrorCode.INVALID, "step"),
        (frame({"type": "observation", "body": observation_body(teleport=True)}), ErrorCode.INVALID, "teleport"),
        (
            frame({"type": "observation", "body": {k: v for k, v in observation_body().items() if k != "ego"}}),
            ErrorCode.INVALID,
            "ego",
        ),
        (frame({"type": "observation", "body": observation_body(sim_time_s=float("nan"))}), ErrorCode.NON_FINITE, None),
        (raster_frame("float32", [224, 224, 5], 1003520, b"\x00" * 10), ErrorCode.MALFORMED, "arrays.0"),
        (raster_frame("float16", [1], 2, b"\x00" * 2), ErrorCode.MALFORMED, "arrays.0.dtype"),
        (raster_frame("float32", [2], 8, np.array([1.0, np.inf], "<f4").tobytes()), ErrorCode.NON_FINITE, "arrays.0"),
        (raster_frame("float32", [2], 8, b"\x00" * 8), ErrorCode.INVALID, "raster"),
    ],
)
def test_bad_input_is_a_typed_error_naming_the_field(data, code, field):
    with pytest.raises(ProtocolError) as caught:
        decode(data)
    assert caught.value.code == code
    if field is not None:
        assert caught.value.field == field


def test_a_string_nan_ego_position_is_not_coerced_and_names_its_field():
    with pytest.raises(ProtocolError) as caught:
        decode(
            frame(
                {
                    "type": "observation",
                    "body": observation_body(ego={"x_m": "NaN", "y_m": 0, "yaw_rad": 0, "vx_mps": 0, "vy_mps": 0}),
                }
            )
        )
    assert caught.value.code == ErrorCode.INVALID
    assert caught.value.field == "ego.x_m"


def test_oversized_messages_are_refused_before_parsing():
    with pytest.raises(ProtocolError) as caught:
        decode(b"\x00" * 101, max_bytes=100)
    assert caught.value.code == ErrorCode.OVERSIZED


def test_minor_version_differences_are_accepted_and_major_refused():
    check_compatible("1.7.3")
    decode(frame({"type": "observation", "body": observation_body(protocol_version="1.9.0")}))
    with pytest.raises(ProtocolError):
        check_compatible("0.9.0")
    with pytest.raises(ProtocolError):
        check_compatible("one")


def test_committed_schema_is_current_and_valid():
    import jsonschema

    assert SCHEMA_PATH.read_text() == schema_text(), "run `bcssn-sim protocol schema --out` and commit"
    schema = json.loads(schema_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    body = peek_header(encode(golden_messages()["map"]))["body"] | {"kind": "map"}
    jsonschema.validate(body, schema)


def test_keys_are_built_in_one_place_and_reject_wildcards():
    assert keys.step("w-1") == "bcssn/v1/world/w-1/step"
    assert keys.world_id_of(keys.error("w-1")) == "w-1"
    for bad in ["", "a/b", "*", "a b", "x" * 65]:
        with pytest.raises(ValueError):
            keys.world_id_of(keys.step(bad))
