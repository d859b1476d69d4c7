"""``bcssn-sim csharp-client``: build the Unity package's C# reference client under mono (``bridge.csharp_client``)
and run it against a running ``bcssn-sim serve``; what ``make csharp-client`` runs."""

import argparse
import sys

from bcssn_sim import settings
from bcssn_sim.cli.arguments import add_connect_argument

HELP = "build the Unity package's C# reference client (mono) and run it against a running server"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"{HELP}; it prints one JSON line (world_id, episodes, steps, collisions, latency p50/p99 ms). "
        "Arguments after -- go to the client (see its usage line)."
    )
    add_connect_argument(parser, "the server (the C# client takes exactly one)")
    parser.add_argument("--episodes", type=int, default=1, metavar="N")
    settings.add_arguments(parser, settings.CACHE)
    parser.add_argument("client_args", nargs=argparse.REMAINDER, help="further client arguments, after --")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import subprocess

    from bridge.csharp_client import CSharpUnavailable, build_client, client_command, mono_environment

    environ = settings.process_environment()
    cache_dir = settings.from_arguments(settings.CACHE, args, environ=environ).cache_dir

    if args.connect is None or len(args.connect) != 1:
        print("bcssn-sim csharp-client: give the server's endpoint as one --connect ENDPOINT", file=sys.stderr)
        return 2
    extra = args.client_args[1:] if args.client_args[:1] == ["--"] else args.client_args
    try:
        client = build_client(cache_dir / "build")
        command = client_command(client, "--connect", args.connect[0], "--episodes", str(args.episodes), *extra)
        return subprocess.run(command, env=mono_environment(environ, cache_dir), check=False).returncode
    except CSharpUnavailable as exc:
        print(f"bcssn-sim csharp-client: {exc}", file=sys.stderr)
        return 1
