"""Semantic version of the wire contract and the compatibility rule.

A peer with a different MAJOR version is refused. MINOR and PATCH differences are accepted: a minor
version only adds optional fields (and keys), so a receiver ignores the fields it does not know when
the sender's minor version is newer than its own, and refuses unknown fields otherwise (from a peer of
the same or an older version an unknown field is a typo, which must not pass silently).
"""

import re

from unity_protocol.errors import ErrorCode, ProtocolError

PROTOCOL_VERSION = "1.4.0"
VERSION_PATTERN = r"^(0|[1-9][0-9]*)\.(0|[1-9][0-9]*)\.(0|[1-9][0-9]*)$"
_VERSION = re.compile(VERSION_PATTERN, re.ASCII)


def parse_version(version: object) -> tuple[int, int, int]:
    """Split ``MAJOR.MINOR.PATCH`` (ASCII digits, no leading zeros) into integers; anything else is a ProtocolError."""
    match = _VERSION.match(version) if isinstance(version, str) and len(version) <= 32 else None
    if match is None:
        shown = repr(version)[:40] if isinstance(version, str) else type(version).__name__
        raise ProtocolError(
            ErrorCode.VERSION_MISMATCH, f"protocol_version {shown} is not MAJOR.MINOR.PATCH", field="protocol_version"
        )
    major, minor, patch = (int(p) for p in match.groups())
    return major, minor, patch


def check_compatible(version: object, ours: str = PROTOCOL_VERSION) -> bool:
    """Raise ProtocolError(VERSION_MISMATCH) when ``version`` has another major version than ``ours``.

    Returns True when the sender's minor version is newer than ours (its unknown fields are to be ignored).
    """
    theirs, mine = parse_version(version), parse_version(ours)
    if theirs[0] != mine[0]:
        raise ProtocolError(
            ErrorCode.VERSION_MISMATCH,
            f"protocol major version {version} is not compatible with {ours}",
            field="protocol_version",
        )
    return theirs[1] > mine[1]
