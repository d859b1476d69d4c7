"""JSON Schema of every message, exported from the pydantic models (``bcssn-sim protocol schema``)."""

import json
from pathlib import Path

from pydantic import TypeAdapter

from unity_protocol.messages import ActionBatch, AnyMessage, ObservationBatch
from unity_protocol.version import PROTOCOL_VERSION

SCHEMA_PATH = Path(__file__).parent / "schema" / "messages.schema.json"
BATCH_SCHEMA_NAME = "batch.schema.json"
"""The pools' batch messages (since 1.4), beside the messages' schema: Python pools send them, the C# package
(generated from messages.schema.json) does not."""


def message_schema() -> dict:
    """One schema with every message under ``$defs`` and a discriminated union at the top."""
    return _titled(TypeAdapter(AnyMessage).json_schema(mode="serialization"), "")


def batch_schema() -> dict:
    """The batch messages (ObservationBatch, ActionBatch) the same way."""
    schema = TypeAdapter(ObservationBatch | ActionBatch).json_schema(mode="serialization")
    return _titled(schema, " (pools' batch messages)")


def _titled(schema: dict, what: str) -> dict:
    for definition in schema["$defs"].values():  # defaulted in Python constructors, required on the wire
        if "protocol_version" in definition.get("properties", {}):
            definition["required"] = sorted({*definition.get("required", []), "protocol_version"})
    schema["title"] = f"bcssn-sim wire protocol {PROTOCOL_VERSION}{what}"
    schema["description"] = (
        "Body of a message. On the wire it is the 'body' of the JSON header (see "
        "unity_protocol/codec.py); the 'kind' tag travels as the header's 'type'. Unknown "
        "fields are refused unless the sender's minor version is newer than the receiver's "
        "(then they are ignored); numbers are never coerced from strings or booleans."
    )
    return schema


def schema_text() -> str:
    return json.dumps(message_schema(), indent=2, sort_keys=True) + "\n"


def batch_schema_text() -> str:
    return json.dumps(batch_schema(), indent=2, sort_keys=True) + "\n"


def write_schema(path: Path = SCHEMA_PATH) -> Path:
    """Write the messages' schema at ``path`` and the batch messages' beside it (BATCH_SCHEMA_NAME)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(schema_text())
    path.with_name(BATCH_SCHEMA_NAME).write_text(batch_schema_text())
    return path
