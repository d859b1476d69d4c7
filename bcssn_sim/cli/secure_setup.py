"""``bcssn-sim secure-setup``: write Zenoh TLS + user/password + per-world ACL configs (``server.security``)."""

import argparse
from pathlib import Path

from bridge.endpoints import DEFAULT_ADDRESS

DEFAULT_TLS_ENDPOINT = f"tls/{DEFAULT_ADDRESS}"

HELP = "write Zenoh TLS + user/password + per-world ACL configs for a server and its worlds"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--worlds", nargs="+", required=True, metavar="ID", help="the world ids to give credentials")
    parser.add_argument(
        "--listen",
        default=DEFAULT_TLS_ENDPOINT,
        metavar="ENDPOINT",
        help=f"the server's TLS endpoint (default {DEFAULT_TLS_ENDPOINT})",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="where to write the configs")
    parser.add_argument("--ca", type=Path, help="your CA certificate (default: make a throwaway PKI)")
    parser.add_argument("--cert", type=Path, help="your server certificate (with --ca and --key)")
    parser.add_argument("--key", type=Path, help="your server's private key")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from server.security import Certificates, write_secure_setup

    given = [args.ca, args.cert, args.key]
    if any(given) and not all(given):
        raise SystemExit("bcssn-sim secure-setup: --ca, --cert and --key go together")
    certs = Certificates(args.ca, args.cert, args.key) if all(given) else None
    try:
        written = write_secure_setup(args.out, args.worlds, args.listen, certs)
    except ValueError as exc:  # a world id that cannot be a Zenoh user name
        raise SystemExit(f"bcssn-sim secure-setup: {exc}") from None
    print(f"server machine ({written['server'].parent}/): bcssn-sim serve --zenoh-config {written['server']}")
    for world_id in args.worlds:
        print(
            f"world {world_id} (this file alone): bcssn-sim world --world-id {world_id} "
            f"--zenoh-config {written[world_id]}"
        )
    if certs is None:
        print(f"the throwaway CA's key is in {args.out / 'ca'}/: hand it to no machine")
    print(f"passwords are in {written['users']} and the world files (mode 600): keep them out of version control")
    return 0
