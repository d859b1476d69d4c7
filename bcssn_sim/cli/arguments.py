"""The arguments that several commands share, each defined once.

``--connect ENDPOINT`` (repeatable) means one thing in every command: the Zenoh endpoint(s) that this
process's own session connects to, as in zenoh-python's examples. For ``world`` that is the server (or
a router of its network); for ``serve`` it is an existing router network, which makes the server a peer
of that network instead of the router. ``--listen ENDPOINT`` is where a session listens.
"""

import argparse
from collections.abc import Callable
from pathlib import Path

from bcssn_sim.run.config import MAX_WORLDS
from bridge.endpoints import check_endpoint


def zenoh_endpoint(text: str) -> str:
    """argparse type of ``--connect`` / ``--listen``: a malformed endpoint is a usage error, not a traceback
    from Zenoh when the session opens."""
    try:
        return check_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def existing_file(text: str) -> Path:
    """argparse type of input files: a missing one is a usage error before any session opens."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    return path


def positive_int(text: str) -> int:
    """argparse type of counts that must be at least 1."""
    return _int_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    """argparse type of seeds and indices (numpy's generators take no negative seed)."""
    return _int_at_least(text, 0, "a non-negative integer")


def _int_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{value} is not {what}")
    return value


def world_count(text: str) -> int:
    """argparse type of ``--worlds``: 1 .. MAX_WORLDS (each world is a Zenoh client of one eval's server)."""
    value = positive_int(text)
    if value > MAX_WORLDS:
        raise argparse.ArgumentTypeError(f"{value} is more than the {MAX_WORLDS} worlds one run starts")
    return value


def add_connect_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--connect ENDPOINT`` (repeatable; None when not given); ``what`` says what it reaches in this command."""
    parser.add_argument(
        "--connect",
        action="append",
        type=zenoh_endpoint,
        default=None,
        metavar="ENDPOINT",
        help=f"Zenoh endpoint this process's session connects to (repeatable): {what}",
    )


def add_zenoh_config_argument(parser: argparse.ArgumentParser) -> None:
    """``--zenoh-config FILE``, as every command that opens a Zenoh session takes it."""
    parser.add_argument(
        "--zenoh-config",
        type=existing_file,
        default=None,
        metavar="FILE.json5",
        help="a Zenoh JSON5 config (TLS / mTLS certificates, user-password, access control) laid "
        "under this command's own mode and endpoints; see the README's 'Security'",
    )


def add_mock_world_arguments(parser: argparse.ArgumentParser, ego_model_default: str) -> None:
    """``--ego-model`` and ``--perception``: how the mock world moves its ego and what the server plans on."""
    parser.add_argument(
        "--ego-model",
        choices=("kinematic", "dynamic"),
        default=ego_model_default,
        help=f"how the mock world moves the ego: kinematic follows the planned trajectory, dynamic applies the "
        f"action's controls as forces (default {ego_model_default})",
    )
    parser.add_argument(
        "--perception",
        choices=("privileged", "camera"),
        default="privileged",
        help="camera: the world also sends a front camera's pixel detections and the server plans on them",
    )


def print_or_write_schema(out: Path | None, text: Callable[[], str], write: Callable[[Path], Path]) -> int:
    """A ``schema`` sub-command: the schema on stdout, or written to ``out`` (its path printed)."""
    if out:
        print(write(out))
    else:
        print(text(), end="")
    return 0
