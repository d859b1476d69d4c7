"""``bcssn-sim protocol``: export the JSON Schema, the golden byte vectors and the C# messages generated from them."""

import argparse
import sys
from pathlib import Path

from bcssn_sim.cli.arguments import print_or_write_schema
from unity_protocol.csharp_codegen import CSHARP_PATH, REGENERATE_COMMAND, StaleSchema, csharp_text, write_csharp
from unity_protocol.golden import GOLDEN_DIR, write_golden
from unity_protocol.schema import SCHEMA_PATH, schema_text, write_schema

HELP = "export the wire protocol's JSON Schema, golden vectors and generated C# messages"


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="protocol_command", required=True)
    schema = sub.add_parser("schema", help="print the messages' JSON Schema, or write it with --out")
    schema.add_argument("--out", type=Path, help=f"write here (the committed copy is {SCHEMA_PATH.name})")
    schema.set_defaults(run=_schema)
    golden = sub.add_parser("golden", help="rewrite the golden byte vectors (only when the contract changes)")
    golden.add_argument("--dir", type=Path, default=GOLDEN_DIR)
    golden.set_defaults(run=_golden)
    csharp = sub.add_parser(
        "csharp", help="print the Unity package's C# messages generated from the committed schema, or write them"
    )
    target = csharp.add_mutually_exclusive_group()
    target.add_argument("--write", action="store_true", help=f"regenerate the checked-in {CSHARP_PATH.name}")
    target.add_argument("--out", type=Path, help="write here instead")
    target.add_argument("--check", action="store_true", help=f"exit 1 when the checked-in {CSHARP_PATH.name} is stale")
    csharp.set_defaults(run=_csharp)


def _schema(args: argparse.Namespace) -> int:
    return print_or_write_schema(args.out, schema_text, write_schema)


def _golden(args: argparse.Namespace) -> int:
    for path in write_golden(args.dir):
        print(path)
    return 0


def _csharp(args: argparse.Namespace) -> int:
    try:
        if args.write or args.out:
            print(write_csharp(args.out or CSHARP_PATH))
            return 0
        text = csharp_text()
    except StaleSchema as exc:
        print(f"bcssn-sim protocol csharp: {exc}", file=sys.stderr)
        return 1
    if not args.check:
        print(text, end="")
        return 0
    if CSHARP_PATH.is_file() and CSHARP_PATH.read_text() == text:
        return 0
    print(f"{CSHARP_PATH} is not what the schema generates: run `{REGENERATE_COMMAND}`", file=sys.stderr)
    return 1
