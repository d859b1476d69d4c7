"""The Unity package's C# message classes, generated from the committed JSON Schema.

``bcssn-sim protocol csharp --write`` writes ``unity/Runtime/Protocol/Messages/Messages.g.cs`` from
``schema/messages.schema.json``: one class per object definition (its fields as properties with their C# types,
JSON names, defaults and the schema's descriptions as XML comments, and the ``WriteFields``/``Read`` pair that the
codec calls), one enum per string enum (definitions and inline literals), and the table of message readers by
type tag. What the schema cannot say stays hand-written in partial classes beside it (``Messages.cs``: the
``Message`` base class, constants, checks such as the raster's shape). The test suite regenerates the file into
memory and compares it with the checked-in one (tests/test_csharp_codegen.py).

The committed schema writes its keys sorted; the order of the fields (which is the order on the wire, and the C#
encoder's bytes must equal Python's) is taken from the models' own export, which must equal the committed file.
Standard library and unity_protocol only.
"""

import json
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from unity_protocol.schema import SCHEMA_PATH, message_schema, schema_text

CSHARP_PATH = Path(__file__).parent / "unity" / "Runtime" / "Protocol" / "Messages" / "Messages.g.cs"
REGENERATE_COMMAND = "bcssn-sim protocol csharp --write"
SCHEMA_COMMAND = "bcssn-sim protocol schema --out unity_protocol/schema/messages.schema.json"
NAMESPACE = "Bcssn.Sim.Protocol"

# What the schema cannot say, and the C# side needs:
CLASS_NAMES = {"Action": "ActionMessage", "Environment": "EnvironmentConditions"}
"""C# names of definitions whose Python name would hide System.Action / System.Environment in user code."""
PROPERTY_NAMES = {("ErrorMessage", "message"): "Text"}
"""C# names of fields whose PascalCase name would clash (ErrorMessage.Message would hide the Message type)."""
LITERAL_ENUM_NAMES = {("WorldHello", "mode"): "SteppingMode", ("WorldHello", "perception"): "Perception"}
"""C# names of the enums made for inline literals; any other is named after its definition and field."""
DEFAULT_FACTORIES: dict[tuple[str, str], Any] = {("CameraIntrinsics", "distortion"): [0.0] * 5}
"""Defaults the models make with a default_factory, which the schema does not export (the empty ones need none:
an absent list is empty, an absent object its defaults). The tests check these against the models."""

UNITS = (
    ("_radps", "rad/s"),
    ("_mps", "m/s"),
    ("_kgpm3", "kg/m^3"),
    ("_m2", "m^2"),
    ("_ms", "ms"),
    ("_kg", "kg"),
    ("_rad", "rad"),
    ("_px", "px"),
    ("_m", "m"),
    ("_n", "N"),
    ("_s", "s"),
)
"""Units by field-name suffix (unity_protocol/messages.py), longest first."""

WIRE_DTYPES = {
    "float32": ("Float32Array", "Float32"),
    "uint8": ("UInt8Array", "UInt8"),
    "int32": ("Int32Array", "Int32"),
}
LINE = 120


class UnsupportedSchema(ValueError):
    """The schema has a shape this generator does not map to C# (extend the generator, or the WireReader)."""


class StaleSchema(RuntimeError):
    """The committed schema is not the models' export, so the C# would be generated from an outdated contract."""


def committed_schema(path: Path = SCHEMA_PATH) -> dict[str, Any]:
    """The committed schema with each definition's properties in the models' order (the wire order)."""
    text = path.read_text()
    if path == SCHEMA_PATH and text != schema_text():
        raise StaleSchema(f"{path} is not the models' current schema: run `{SCHEMA_COMMAND}` first")
    schema = json.loads(text)
    exported = message_schema()["$defs"]
    for name, definition in schema["$defs"].items():
        properties = definition.get("properties")
        if properties is None:
            continue
        order = list(exported.get(name, {}).get("properties", {}))
        if sorted(order) != sorted(properties):
            raise StaleSchema(f"{path}: the fields of {name} are not the models' ({SCHEMA_COMMAND})")
        definition["properties"] = {key: properties[key] for key in order}
    return schema


def csharp_text() -> str:
    """The C# file as the committed schema generates it."""
    return generate_csharp(committed_schema())


def write_csharp(path: Path = CSHARP_PATH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(csharp_text())
    return path


def pascal(snake: str) -> str:
    return "".join(part[:1].upper() + part[1:] for part in snake.split("_"))


def wire_spelling(csharp_name: str) -> str:
    """What WireEnum.ToWire makes of a C# enum member name (a mirror of its SnakeCase)."""
    out = []
    for i, char in enumerate(csharp_name):
        if i > 0 and char.isupper() and csharp_name[i - 1].islower():
            out.append("_")
        out.append(char.lower())
    return "".join(out)


def enum_member(value: str, where: str) -> str:
    member = pascal(value)
    if not member.isidentifier() or wire_spelling(member) != value:
        raise UnsupportedSchema(f"{where}: enum value {value!r} has no C# member that WireEnum spells back as it")
    return member


def quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def double_literal(value: object, where: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UnsupportedSchema(f"{where}: default {value!r} is not a number")
    return repr(float(value))


def integer_literal(value: object, where: str) -> str:
    if isinstance(value, bool) or not isinstance(value, int):
        raise UnsupportedSchema(f"{where}: default {value!r} is not an integer")
    return str(value)


def xml(text: str) -> str:
    """Docstring text for an XML comment; ``code`` becomes <c>code</c>."""
    escaped = text.replace("&", "&amp;").replace("<", "&lt;")
    return re.sub(r"``([^`]+)``", r"<c>\1</c>", escaped)


def sentence(text: str, capitalise: bool = False) -> str:
    """``text`` ending in a full stop (and capitalised)."""
    text = text.strip()
    text = text[:1].upper() + text[1:] if capitalise else text
    return text + ("" if text.endswith((".", "!", "?")) else ".")


def doc(summary: str, indent: str, remarks: str | None = None) -> list[str]:
    """An XML doc comment, on one line when it fits."""
    lines = []
    one_line = f"{indent}/// <summary>{summary}</summary>"
    if len(one_line) <= LINE:
        lines.append(one_line)
    else:
        lines.append(f"{indent}/// <summary>")
        width = LINE - len(indent) - 4
        lines += [f"{indent}/// {line}" for line in textwrap.wrap(summary, width, break_on_hyphens=False)]
        lines.append(f"{indent}/// </summary>")
    if remarks:
        lines.append(f"{indent}/// <remarks>{remarks}</remarks>")
    return lines


def number_text(value: float | int) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e18 else repr(value)


def constraints(schema: dict[str, Any]) -> list[str]:
    """The schema's bounds in words: ranges, lengths, item counts, patterns."""
    words = []
    low, high = schema.get("minimum"), schema.get("maximum")
    xlow, xhigh = schema.get("exclusiveMinimum"), schema.get("exclusiveMaximum")
    if any(bound is not None for bound in (low, high, xlow, xhigh)):
        left = f"({number_text(xlow)}" if xlow is not None else f"[{number_text(low)}" if low is not None else "(-inf"
        right = (
            f"{number_text(xhigh)})" if xhigh is not None else f"{number_text(high)}]" if high is not None else "inf)"
        )
        words.append(f"in {left}, {right}")
    least, most = schema.get("minItems"), schema.get("maxItems")
    if "prefixItems" not in schema:
        if least is not None and least == most:
            words.append(f"exactly {least} items")
        elif least is not None and most is not None:
            words.append(f"{least} to {most} items")
        elif most is not None:
            words.append(f"at most {most} items")
        elif least is not None:
            words.append(f"at least {least} items")
    shortest, longest = schema.get("minLength"), schema.get("maxLength")
    if shortest is not None and longest is not None:
        words.append(f"{shortest} to {longest} characters")
    elif longest is not None:
        words.append(f"at most {longest} characters")
    if "pattern" in schema:
        words.append(f"matching <c>{xml(schema['pattern'])}</c>")
    return words


@dataclass(frozen=True)
class Enum:
    name: str
    values: tuple[str, ...]
    summary: str


@dataclass(frozen=True)
class Field:
    wire: str
    name: str
    type: str
    init: str | None
    read: str
    write: str
    summary: str


class Generator:
    def __init__(self, schema: dict[str, Any]) -> None:
        self.defs: dict[str, Any] = schema["$defs"]
        self.discriminator: dict[str, str] = schema["discriminator"]["mapping"]
        self.enums: dict[str, Enum] = {}

    def class_name(self, definition: str) -> str:
        return CLASS_NAMES.get(definition, definition)

    def ref(self, schema: dict[str, Any], where: str) -> str:
        prefix = "#/$defs/"
        if not schema["$ref"].startswith(prefix) or schema["$ref"][len(prefix) :] not in self.defs:
            raise UnsupportedSchema(f"{where}: reference {schema['$ref']} is not a definition of this schema")
        return schema["$ref"][len(prefix) :]

    def add_enum(self, name: str, values: list[str], summary: str, where: str) -> str:
        if not values or not all(isinstance(v, str) for v in values):
            raise UnsupportedSchema(f"{where}: only enums of strings map to C# enums")
        for value in values:
            enum_member(value, where)
        known = self.enums.get(name)
        if known is not None and known.values != tuple(values):
            raise UnsupportedSchema(f"{where}: two enums named {name} with different values")
        if known is None:
            self.enums[name] = Enum(name, tuple(values), summary)
        return name

    def definition_enum(self, definition: str) -> str:
        schema = self.defs[definition]
        spelled = ", ".join(quote(v) for v in schema["enum"])
        summary = sentence(xml(schema["description"]), capitalise=True) + " " if "description" in schema else ""
        return self.add_enum(
            definition, schema["enum"], f"{summary}Wire strings {spelled} (<c>$defs/{definition}</c>).", definition
        )

    def shape(self, schema: dict[str, Any], where: str, owner: str, prop: str) -> tuple[str, Any]:
        """What a (non-null) property schema is: a kind and its argument."""
        if "$ref" in schema:
            target = self.ref(schema, where)
            if "enum" in self.defs[target]:
                return "enum", self.definition_enum(target)
            if "properties" in self.defs[target]:
                return "object", self.class_name(target)
            raise UnsupportedSchema(f"{where}: {target} is neither an enum nor an object")
        if "x-dtype" in schema:
            if schema["x-dtype"] not in WIRE_DTYPES:
                raise UnsupportedSchema(f"{where}: array dtype {schema['x-dtype']} is not a wire dtype")
            return "array", schema["x-dtype"]
        if "enum" in schema:
            name = LITERAL_ENUM_NAMES.get((owner, prop), self.class_name(owner) + pascal(prop))
            spelled = ", ".join(quote(v) for v in schema["enum"])
            described = sentence(xml(schema["description"]), capitalise=True) + " " if "description" in schema else ""
            summary = f"{described}Wire strings {spelled} of <c>{owner}.{prop}</c>."
            return "enum", self.add_enum(name, schema["enum"], summary, where)
        kind = schema.get("type")
        if kind in ("string", "integer", "number"):
            return kind, None
        if kind == "array" and "prefixItems" in schema:
            items = [self.shape(item, f"{where}[{i}]", owner, prop) for i, item in enumerate(schema["prefixItems"])]
            if len(items) in (2, 3) and all(item == ("number", None) for item in items):
                return f"point{len(items)}", None
            if len(items) == 3 and all(item == ("point3", None) for item in items):
                return "point3_rows", 3
            raise UnsupportedSchema(f"{where}: only [x, y], [x, y, z] and three [x, y, z] rows map to C# tuples")
        if kind == "array" and "items" in schema:
            item = self.shape(schema["items"], f"{where}[]", owner, prop)
            lists = {
                "object": "objects",
                "string": "texts",
                "number": "numbers",
                "point2": "polyline",
                "polyline": "polylines",
            }
            if item[0] not in lists:
                raise UnsupportedSchema(f"{where}: lists of {item[0]} do not map to C#")
            return lists[item[0]], item[1]
        if kind == "object" and "propertyNames" in schema:
            keys = self.shape(schema["propertyNames"], f"{where} keys", owner, prop)
            values = schema.get("additionalProperties")
            if keys[0] != "enum" or not isinstance(values, dict) or values.get("type") != "integer":
                raise UnsupportedSchema(f"{where}: only maps from an enum to integers (counts) map to C#")
            return "counts", keys[1]
        raise UnsupportedSchema(f"{where}: {json.dumps(schema, sort_keys=True)[:200]} does not map to C#")

    def field(self, owner: str, wire: str, schema: dict[str, Any], required: bool) -> Field:
        where = f"{owner}.{wire}"
        nullable = False
        inner = schema
        if "anyOf" in schema:
            branches = [b for b in schema["anyOf"] if b != {"type": "null"}]
            if len(branches) != 1 or len(schema["anyOf"]) != 2:
                raise UnsupportedSchema(f"{where}: only 'X or null' unions map to C#")
            nullable, inner = True, branches[0]
        kind, arg = self.shape(inner, where, owner, wire)
        has_default = "default" in schema and schema["default"] is not None
        default = schema.get("default")
        name = PROPERTY_NAMES.get((owner, wire), pascal(wire))
        n = quote(wire)
        init: str | None = None
        if (owner, wire) in DEFAULT_FACTORIES:
            if kind != "numbers" or has_default or required:
                raise UnsupportedSchema(f"{where}: a default factory is only known for optional lists of numbers")
        elif not required and not nullable and not has_default and kind in ("string", "integer", "number", "enum"):
            raise UnsupportedSchema(f"{where}: an optional scalar needs a default or null")
        if nullable and kind not in ("string", "integer", "number", "object", "array"):
            raise UnsupportedSchema(f"{where}: a nullable {kind} does not map to C#")
        if kind == "array" and not nullable:
            raise UnsupportedSchema(f"{where}: array fields must be optional (null)")
        if has_default and kind in ("string", "enum") and not isinstance(default, str):
            raise UnsupportedSchema(f"{where}: default {default!r} is not a string")

        if kind == "string":
            type_ = "string"
            init = quote(str(default)) if has_default else None
            read = f"r.Text({n}, {init})" if has_default else f"r.Text({n}, null)" if nullable else f"r.Text({n})"
            write = f"w.OptionalText({n}, {name})" if nullable else f"w.Text({n}, {name})"
        elif kind in ("integer", "number"):
            csharp, method = ("long", "Integer") if kind == "integer" else ("double", "Number")
            type_ = csharp + ("?" if nullable else "")
            literal = integer_literal if kind == "integer" else double_literal
            init = literal(default, where) if has_default else None
            if nullable:
                read = f"r.Optional{method}({n})"
            else:
                read = f"r.{method}({n}, {init})" if has_default else f"r.{method}({n})"
            write = f"w.Optional{method}({n}, {name})" if nullable else f"w.{method}({n}, {name})"
        elif kind == "enum":
            type_ = arg
            if has_default:
                init = f"{arg}.{enum_member(str(default), where)}"
                read = f"r.Enum({n}, {init})"
            else:
                read = f"r.Enum<{arg}>({n})"
            write = f"w.Enum({n}, {name})"
        elif kind == "object":
            type_ = arg
            if nullable:
                read, write = f"r.OptionalObject({n}, {arg}.Read)", f"w.OptionalObject({n}, {name})"
            else:
                init = f"new {arg}()"
                read = f"r.Object({n}, {arg}.Read)" if required else f"r.OptionalObject({n}, {arg}.Read) ?? {init}"
                write = f"w.Object({n}, {name})"
        elif kind == "array":
            type_, member = WIRE_DTYPES[arg]
            read, write = f"r.OptionalArray<{type_}>({n}, WireDType.{member})", f"w.OptionalArray({n}, {name})"
        elif kind == "objects":
            type_, init = f"List<{arg}>", f"new List<{arg}>()"
            count = inner.get("minItems")
            fixed = count is not None and count == inner.get("maxItems")
            read = f"r.Objects({n}, {arg}.Read, {count})" if fixed else f"r.Objects({n}, {arg}.Read)"
            write = f"w.Objects({n}, {name})"
        elif kind == "texts":
            type_, init, read, write = "List<string>", "new List<string>()", f"r.Texts({n})", f"w.Texts({n}, {name})"
        elif kind == "numbers":
            values = DEFAULT_FACTORIES.get((owner, wire), [])
            items = ", ".join(double_literal(v, where) for v in values)
            type_, init = "List<double>", ("new List<double> { " + items + " }" if items else "new List<double>()")
            read, write = f"r.Numbers({n}, {init})", f"w.Numbers({n}, {name})"
        elif kind == "polyline":
            if not required:
                raise UnsupportedSchema(f"{where}: an optional polyline does not map to C#")
            type_, init, read, write = (
                "List<Point2>",
                "new List<Point2>()",
                f"r.Polyline({n})",
                f"w.Polyline({n}, {name})",
            )
        elif kind == "polylines":
            type_, init = "List<List<Point2>>", "new List<List<Point2>>()"
            read, write = f"r.Polylines({n})", f"w.Polylines({n}, {name})"
        elif kind in ("point3", "point3_rows"):
            if not required:
                raise UnsupportedSchema(f"{where}: an optional point does not map to C#")
            if kind == "point3":
                type_, read, write = "Point3", f"r.Point({n})", f"w.Point({n}, {name})"
            else:
                type_, init = "Point3[]", f"new Point3[{arg}]"
                read, write = f"r.Points({n}, {arg})", f"w.Points({n}, {name})"
        elif kind == "counts":
            type_, init = f"Dictionary<{arg}, long>", f"new Dictionary<{arg}, long>()"
            read, write = f"r.CountsByEnum<{arg}>({n})", f"w.CountsByEnum({n}, {name})"
        else:
            raise UnsupportedSchema(f"{where}: {kind} fields do not map to C#")

        unit = next((f" ({unit})" for suffix, unit in UNITS if wire.endswith(suffix)), "")
        words = constraints(inner)
        if required:
            words.append("required")
        elif nullable:
            words.append("optional: null is not sent")
        elif has_default:
            words.append(f"optional, default {xml(json.dumps(default))}")
        else:
            words.append("optional")
        described = sentence(xml(schema["description"])) + " " if "description" in schema else ""
        summary = f"<c>{wire}</c>{unit}: {described}{sentence('; '.join(words), capitalise=True)}"
        return Field(wire, name, type_, init, read, write, summary)

    def class_lines(self, definition: str) -> list[str]:
        schema = self.defs[definition]
        name = self.class_name(definition)
        properties: dict[str, Any] = schema["properties"]
        required = set(schema.get("required", []))
        kind = properties.get("kind", {}).get("const")
        is_message = kind is not None
        if is_message and self.discriminator.get(kind) != f"#/$defs/{definition}":
            raise UnsupportedSchema(f"{definition}: message type {kind!r} is not in the schema's discriminator")
        fields = [
            self.field(definition, wire, prop, wire in required)
            for wire, prop in properties.items()
            if wire not in ("kind", "protocol_version") or not is_message
        ]
        if not is_message and any(f.wire in ("kind", "protocol_version") for f in fields):
            raise UnsupportedSchema(f"{definition}: only messages (with a kind) carry protocol_version")
        summary = (
            sentence(xml(schema["description"]), capitalise=True)
            if "description" in schema
            else f"The {definition} object."
        )
        remarks = f"<c>$defs/{definition}</c>" + (f", message type {quote(kind)}" if is_message else "")
        base = "Message" if is_message else "IWireObject"
        lines = doc(summary, "    ", remarks)
        lines += [f"    public sealed partial class {name} : {base}", "    {"]
        if is_message:
            lines += [
                "        /// <inheritdoc/>",
                f"        public override string Kind {{ get {{ return {quote(kind)}; }} }}",
            ]
        for f in fields:
            lines += doc(f.summary, "        ")
            initialiser = f" = {f.init};" if f.init is not None else ""
            lines.append(f"        public {f.type} {f.name} {{ get; set; }}{initialiser}")
        lines.append("")
        lines.append("        /// <inheritdoc/>")
        if is_message:
            lines.append("        protected override void WriteBody(WireWriter w)")
        else:
            lines.append("        public void WriteFields(WireWriter w)")
        lines.append("        {")
        lines += [f"            {f.write};" for f in fields]
        lines.append("        }")
        lines.append("")
        lines += doc("Reads the object; an absent optional field is its default.", "        ")
        lines += [
            f"        public static {name} Read(WireReader r)",
            "        {",
            f"            var read = new {name}",
            "            {",
        ]
        if is_message:
            lines.append('                ProtocolVersion = r.Text("protocol_version"),')
        lines += [f"                {f.name} = {f.read}," for f in fields]
        lines += ["            };", "            read.OnRead(r);", "            return read;", "        }", ""]
        lines += doc("Checks what the schema cannot say (a hand-written partial may implement it).", "        ")
        lines += ["        partial void OnRead(WireReader reader);", "    }"]
        return lines

    def enum_lines(self, enum: Enum) -> list[str]:
        lines = doc(enum.summary, "    ")
        lines += [f"    public enum {enum.name}", "    {"]
        for value in enum.values:
            lines.append(f"        /// <summary>Wire string {quote(value)}.</summary>")
            lines.append(f"        {enum_member(value, enum.name)},")
        lines.append("    }")
        return lines

    def readers_lines(self) -> list[str]:
        lines = ["    public abstract partial class Message", "    {"]
        lines += doc(
            "Reads each message's body, by its type tag (the header's \"type\", the schema's discriminator).",
            "        ",
        )
        lines.append("        internal static readonly Dictionary<string, Func<WireReader, Message>> Readers =")
        lines.append("            new Dictionary<string, Func<WireReader, Message>>")
        lines.append("            {")
        for kind, target in self.discriminator.items():
            name = self.class_name(self.ref({"$ref": target}, f"discriminator {kind}"))
            lines.append(f"                {{ {quote(kind)}, {name}.Read }},")
        lines += ["            };", "    }"]
        return lines

    def generate(self) -> str:
        for name, definition in self.defs.items():  # the definitions' enums first, then the literals as met
            if "enum" in definition:
                self.definition_enum(name)
        classes = [self.class_lines(name) for name, d in self.defs.items() if "properties" in d]
        blocks = [self.enum_lines(e) for e in self.enums.values()] + classes + [self.readers_lines()]
        header = [
            "// <auto-generated>",
            f"// Generated from unity_protocol/schema/messages.schema.json by `{REGENERATE_COMMAND}`",
            "// (unity_protocol/csharp_codegen.py). Do not edit: change unity_protocol/messages.py, export the schema",
            f"// (`{SCHEMA_COMMAND}`) and regenerate. The schema's optional",
            "// fields are all here; which of them this package sends is the hand-written code's (WireVersion).",
            "// </auto-generated>",
            "using System;",
            "using System.Collections.Generic;",
            "",
            f"namespace {NAMESPACE}",
            "{",
        ]
        body: list[str] = []
        for block in blocks:
            if body:
                body.append("")
            body += block
        return "\n".join(header + body + ["}", ""])


def generate_csharp(schema: dict[str, Any]) -> str:
    """The C# source for ``schema`` (a JSON Schema as ``unity_protocol.schema.message_schema`` writes it, with
    each definition's properties in wire order)."""
    return Generator(schema).generate()
