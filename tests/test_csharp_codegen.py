"""The Unity package's C# messages are generated from the committed JSON Schema (unity_protocol/csharp_codegen.py):
the checked-in Messages.g.cs is what the generator writes now, the generator knows every shape the schema uses and
refuses what it does not know, and the few things it is told beside the schema agree with the models. That the
generated C# compiles and reads and writes the golden vectors byte for byte is tests/test_unity_csharp.py's."""

import copy
import difflib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from unity_protocol import csharp_codegen as codegen
from unity_protocol import messages
from unity_protocol.schema import SCHEMA_PATH, message_schema


def test_checked_in_csharp_is_what_the_schema_generates() -> None:
    expected = codegen.csharp_text()
    actual = codegen.CSHARP_PATH.read_text() if codegen.CSHARP_PATH.is_file() else ""
    if actual != expected:
        diff = "".join(
            list(
                difflib.unified_diff(
                    actual.splitlines(keepends=True),
                    expected.splitlines(keepends=True),
                    "checked in",
                    "generated",
                )
            )[:60]
        )
        pytest.fail(f"{codegen.CSHARP_PATH} is stale: run `{codegen.REGENERATE_COMMAND}` and commit it\n{diff}")


def test_the_cli_check_agrees() -> None:
    command = [sys.executable, "-m", "bcssn_sim.cli", "protocol", "csharp", "--check"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr


def test_every_definition_and_field_is_generated() -> None:
    text = codegen.csharp_text()
    schema = message_schema()
    for name, definition in schema["$defs"].items():
        csharp = codegen.CLASS_NAMES.get(name, name)
        if "enum" in definition:
            assert f"public enum {csharp}\n" in text, name
            continue
        assert f"public sealed partial class {csharp} :" in text, name
        for wire in definition["properties"]:
            if wire == "kind":
                continue
            assert re.search(rf'\w+\("{wire}"', text), f"{name}.{wire}"
    for kind, ref in schema["discriminator"]["mapping"].items():
        csharp = codegen.CLASS_NAMES.get(ref.rsplit("/", 1)[1], ref.rsplit("/", 1)[1])
        assert f'{{ "{kind}", {csharp}.Read }}' in text


def test_fields_are_written_in_the_models_order() -> None:
    """The C# encoder's bytes equal Python's only when the fields go in the models' order (the committed schema
    sorts its keys, so the order comes from the models' export)."""
    text = codegen.csharp_text()
    body = text.split("public sealed partial class Observation : Message", 1)[1].split("WriteBody(WireWriter w)", 1)[1]
    written = re.findall(r'w\.\w+\("(\w+)"', body.split("}", 1)[0])
    assert written == [f for f in messages.Observation.model_fields if f not in ("protocol_version", "kind")]


def test_default_factories_the_schema_does_not_carry_agree_with_the_models() -> None:
    for (definition, field), value in codegen.DEFAULT_FACTORIES.items():
        model = getattr(messages, definition)
        factory = model.model_fields[field].default_factory
        assert factory is not None and factory() == value, f"{definition}.{field}"


def test_every_optional_field_without_a_schema_default_is_empty_or_known() -> None:
    """A field the models default with a factory has no default in the schema; the generator makes an empty list,
    dict or a default object of it, which must be what the model makes, unless DEFAULT_FACTORIES says otherwise."""
    for name, definition in message_schema()["$defs"].items():
        model = getattr(messages, name, None)
        for field in definition.get("properties", {}):
            info = model.model_fields[field] if model is not None else None
            if info is None or info.default_factory is None or (name, field) in codegen.DEFAULT_FACTORIES:
                continue
            made = info.default_factory()
            assert made in ([], {}) or made == type(made)(), f"{name}.{field}: add it to DEFAULT_FACTORIES"


def test_enum_members_spell_back_as_the_wire_strings() -> None:
    assert codegen.enum_member("version_mismatch", "x") == "VersionMismatch"
    assert codegen.wire_spelling("NonFinite") == "non_finite"
    for value in ("a_b_c", "9lives", "lock-step"):  # ABC spells back "abc"; the others are no identifiers
        with pytest.raises(codegen.UnsupportedSchema, match="no C# member"):
            codegen.enum_member(value, "x")


_NUMBER = {"type": "number"}


def _schema() -> dict:
    return codegen.committed_schema()


@pytest.mark.parametrize(
    ("definition", "field", "replacement", "message"),
    [
        ("Waypoint", "x_m", {"type": "boolean"}, "does not map to C#"),
        ("Lane", "successors", {"type": "array", "items": {"type": "array", "prefixItems": [_NUMBER] * 3}}, "lists of"),
        ("EpisodeEnd", "collisions", {"type": "object", "propertyNames": {"type": "string"}}, "counts"),
        ("Observation", "camera", {"anyOf": [{"type": "string"}, {"type": "integer"}]}, "'X or null'"),
        ("Waypoint", "x_m", {"$ref": "#/$defs/Nowhere"}, "not a definition"),
        ("WorldHello", "mode", {"type": "string", "enum": ["lock-step"]}, "no C# member"),
    ],
)
def test_an_unknown_schema_shape_is_refused_by_name(
    definition: str, field: str, replacement: dict, message: str
) -> None:
    schema = copy.deepcopy(_schema())
    schema["$defs"][definition]["properties"][field] = replacement
    with pytest.raises(codegen.UnsupportedSchema, match=re.escape(message)) as refused:
        codegen.generate_csharp(schema)
    assert f"{definition}.{field}" in str(refused.value)


def test_a_stale_committed_schema_is_refused(tmp_path: Path) -> None:
    stale = json.loads(SCHEMA_PATH.read_text())
    del stale["$defs"]["Waypoint"]["properties"]["yaw_rad"]
    path = tmp_path / "messages.schema.json"
    path.write_text(json.dumps(stale))
    with pytest.raises(codegen.StaleSchema, match="Waypoint"):
        codegen.committed_schema(path)
