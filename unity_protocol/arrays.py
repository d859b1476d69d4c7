"""Array-valued message fields: numpy arrays in Python, raw little-endian bytes on the wire.

A field typed ``Float32Array`` / ``UInt8Array`` holds a numpy array in memory; the codec moves its
bytes out of the JSON header (see ``unity_protocol.codec``). Only these dtypes cross the wire.
"""

from typing import Annotated, Any

import numpy as np
from pydantic import PlainSerializer, PlainValidator, ValidationInfo, WithJsonSchema

FROM_WIRE = "from_wire"
"""Validation-context flag the codec sets: an array decoded from bytes must have its field's dtype exactly."""

WIRE_DTYPES: dict[str, np.dtype] = {
    "float32": np.dtype("<f4"),
    "uint8": np.dtype("u1"),
    "int32": np.dtype("<i4"),
    "float64": np.dtype("<f8"),  # since 1.4: the pools' batched columns, exact to the bit (the C# package sends none)
}


def wire_dtype_name(dtype: np.dtype) -> str:
    """The wire name of a numpy dtype; ValueError for dtypes the protocol does not carry."""
    for name, wire in WIRE_DTYPES.items():
        if np.dtype(dtype).newbyteorder("<") == wire or np.dtype(dtype) == wire:
            return name
    raise ValueError(f"dtype {dtype} is not carried by the protocol (use one of {sorted(WIRE_DTYPES)})")


def _validator(dtype: np.dtype):
    def validate(value: Any, info: ValidationInfo) -> np.ndarray:
        if not isinstance(value, (np.ndarray, list)):
            raise ValueError(f"expected a {dtype.name} array, got {type(value).__name__}")
        array = np.asarray(value)
        if array.dtype != dtype:
            # within a kind (float64 -> float32) is a Python caller's convenience; across kinds is a wrong array
            if array.dtype.kind != dtype.kind or (info.context or {}).get(FROM_WIRE):
                raise ValueError(f"expected a {dtype.name} array, got dtype {array.dtype}")
            array = array.astype(dtype)
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            raise ValueError("array contains NaN or infinity")
        return array

    return validate


def _array_type(name: str) -> Any:
    dtype = WIRE_DTYPES[name]
    return Annotated[
        np.ndarray,
        PlainValidator(_validator(dtype)),
        PlainSerializer(lambda a: a, return_type=Any, when_used="always"),
        WithJsonSchema(
            {
                "type": "object",
                "description": f'{name} array: on the wire a reference {{"$array": i}} into the '
                "header's 'arrays' table, whose bytes follow the header (little-endian, C order).",
                "properties": {"$array": {"type": "integer", "minimum": 0}},
                "required": ["$array"],
                "x-dtype": name,
            }
        ),
    ]


Float32Array = _array_type("float32")
UInt8Array = _array_type("uint8")
Int32Array = _array_type("int32")
Float64Array = _array_type("float64")
