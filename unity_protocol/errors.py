"""Typed protocol errors: what a peer did wrong, as a code, a message and the offending field."""

from enum import Enum


class ErrorCode(str, Enum):
    """Why a message was refused. Sent back on the world's error key."""

    MALFORMED = "malformed"  # not our framing / not JSON / unknown message type
    OVERSIZED = "oversized"  # larger than the receiver's limit
    VERSION_MISMATCH = "version_mismatch"  # different protocol major version
    INVALID = "invalid"  # schema validation failed (missing field, wrong type, out of range)
    NON_FINITE = "non_finite"  # NaN or infinity in a numeric field or array
    UNKNOWN_WORLD = "unknown_world"  # observation before hello, or world id mismatch with the key
    NO_MAP = "no_map"  # the planner needs a map and none was sent for this episode
    WORLD_EXISTS = "world_exists"  # another live session already holds this world id
    INTERNAL = "internal"  # the server failed; the world may retry
    PLANNER_FAILED = "planner_failed"  # the planner raised, or returned a wrong shape or NaN: brake (fallback)
    PLANNER_TIMEOUT = "planner_timeout"  # the planner overran the server's budget: brake (fallback)
    RATE_LIMITED = "rate_limited"  # over a quota (yours, or the server's in total): dropped unread; slow down (1.3)


MAX_ERROR_TEXT = 300
"""Characters of an error message kept: refusals quote what they refuse, and that text is the sender's."""


def bounded(text: str, limit: int = MAX_ERROR_TEXT) -> str:
    """``text`` cut to ``limit`` characters (with a mark), so untrusted input is never echoed unbounded."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


class ProtocolError(Exception):
    """A refused message. ``field`` is a dotted path into the message when one field is to blame."""

    header: dict | None = None
    """The refused message's JSON header when decoding got that far, so that a refusal never parses it again."""

    def __init__(self, code: ErrorCode, message: str, field: str | None = None) -> None:
        self.code = code
        self.message = bounded(message)
        self.field = None if field is None else bounded(field, 120)
        super().__init__(f"{code.value}: {self.message}" + (f" (field {self.field})" if self.field else ""))
