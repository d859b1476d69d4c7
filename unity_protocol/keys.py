"""Every Zenoh key expression of the protocol. Nothing else in the project spells a key.

``bcssn/v1/...``: the ``v1`` is the protocol major version, so peers of another major version
never even see each other's traffic on the data keys; ``server/info`` is still answered for them so
that they get a clear refusal.

Two ways to reach a server (see the README's "Writing a client"):

- server-scoped (since 1.1): a world finds the servers on ``bcssn/v1/server/*/info``, picks one
  (the least loaded), and sends everything on ``bcssn/v1/world/{world_id}/server/{server_id}/...``,
  so that exactly one server plans its steps even when several share a Zenoh network;
- unscoped (1.0): hello on ``bcssn/v1/server/info``, steps on ``bcssn/v1/world/{world_id}/step``;
  answered only by the server that owns the unscoped keys (by default the one that is the router).

Every key a world sends on starts with ``bcssn/v1/world/{world_id}/``, so a Zenoh ACL on that prefix
confines a world's credentials to its own world.
"""

PREFIX = "bcssn/v1"

SERVER_INFO = f"{PREFIX}/server/info"
"""Queryable: answers a ServerInfo. A query carrying a WorldHello registers that world (the 1.0 handshake);
the reply is a ServerInfo, or an ErrorMessage (e.g. version_mismatch)."""

ALL_SERVERS_INFO = f"{PREFIX}/server/*/info"
ALL_SERVERS_ALIVE = f"{PREFIX}/server/*/alive"
ALL_WORLDS_ALIVE = f"{PREFIX}/world/*/alive"

LEAVES = ("hello", "map", "step", "episode", "observation")
"""What a world sends: the handshake, the episode's map, lockstep steps, the episode's end, streaming observations."""


def _validate_chunk(value: str, what: str) -> None:
    if not 1 <= len(value) <= 64 or any(c in _FORBIDDEN or not c.isprintable() or c.isspace() for c in value):
        shown = repr(value[:70]) + ("..." if len(value) > 70 else "")
        raise ValueError(f"invalid {what} {shown}: 1-64 printable characters, none of '/*$?#' or spaces")


_FORBIDDEN = set("/*$?#")


def validate_world_id(world_id: str) -> None:
    """World ids (and server ids) are 1..64 printable characters that are not key-expression syntax."""
    _validate_chunk(world_id, "world id")


def validate_server_id(server_id: str) -> None:
    _validate_chunk(server_id, "server id")


def world_key(world_id: str, leaf: str) -> str:
    """``bcssn/v1/world/{world_id}/{leaf}``; world ids are single key chunks (no '/', '*', '$', '?', '#')."""
    validate_world_id(world_id)
    return f"{PREFIX}/world/{world_id}/{leaf}"


def scoped(world_id: str, server_id: str | None, leaf: str) -> str:
    """What a world sends to one server: ``.../world/{world_id}/server/{server_id}/{leaf}``; unscoped (1.0 keys)
    when ``server_id`` is None."""
    if server_id is None:
        return world_key(world_id, leaf)
    validate_server_id(server_id)
    return world_key(world_id, f"server/{server_id}/{leaf}")


def all_worlds(leaf: str, server_id: str | None = None) -> str:
    """The server side of ``scoped``: every world's ``leaf`` to this server (or unscoped)."""
    return f"{PREFIX}/world/*/{leaf}" if server_id is None else f"{PREFIX}/world/*/server/{server_id}/{leaf}"


def server_info(server_id: str) -> str:
    """Queryable of one server: its ServerInfo (id, planner, load). ``bcssn/v1/server/*/info`` finds them all."""
    validate_server_id(server_id)
    return f"{PREFIX}/server/{server_id}/info"


def server_alive(server_id: str) -> str:
    """Liveliness token a server holds while it serves; a world moves to another server when it goes."""
    validate_server_id(server_id)
    return f"{PREFIX}/server/{server_id}/alive"


def server_id_of(key: str) -> str:
    """The server id in a ``bcssn/v1/server/{id}/...`` key."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != "bcssn" or parts[2] != "server":
        raise ValueError(f"not a server key: {key[:120]}")
    return parts[3]


def alive(world_id: str) -> str:
    """Liveliness token a world holds while it is connected."""
    return world_key(world_id, "alive")


def observation(world_id: str, server_id: str | None = None) -> str:
    """World -> server, streaming mode: Observation (put); the server keeps only the latest."""
    return scoped(world_id, server_id, "observation")


def action(world_id: str) -> str:
    """Server -> world, streaming mode: Action (put)."""
    return world_key(world_id, "action")


def hello(world_id: str, server_id: str | None = None) -> str:
    """World -> server: the WorldHello handshake as a query; the reply is a ServerInfo or an ErrorMessage."""
    return scoped(world_id, server_id, "hello")


def map_(world_id: str, server_id: str | None = None) -> str:
    """World -> server: MapMessage, once per episode. As a query it is acknowledged with a ServerInfo
    (so a lockstep world knows the map arrived before its first step); a plain put is accepted too."""
    return scoped(world_id, server_id, "map")


def step(world_id: str, server_id: str | None = None) -> str:
    """Queryable on the server, lockstep mode: query payload Observation, reply Action or ErrorMessage."""
    return scoped(world_id, server_id, "step")


def batch(pool_id: str, server_id: str) -> str:
    """Queryable on the server (since 1.4; server-scoped only): query payload ObservationBatch, reply ActionBatch
    or ErrorMessage. A pool's key is a world key of its ``pool_id``: an ACL scopes it as it scopes a world."""
    return scoped(pool_id, server_id, "batch")


def episode(world_id: str, server_id: str | None = None) -> str:
    """World -> server: EpisodeEnd with the episode's own metrics; a query, acknowledged with a ServerInfo."""
    return scoped(world_id, server_id, "episode")


def error(world_id: str) -> str:
    """Server -> world: ErrorMessage (put) for every refused message."""
    return world_key(world_id, "error")


def world_id_of(key: str) -> str:
    """The world id in a ``bcssn/v1/world/{id}/...`` key."""
    parts = str(key).split("/")
    if len(parts) < 5 or parts[0] != "bcssn" or parts[2] != "world":
        raise ValueError(f"not a world key: {str(key)[:120]}")
    return parts[3]


def leaf_of(key: str) -> str:
    """The last chunk of a key: what kind of message a world sent on it."""
    return str(key).rsplit("/", 1)[-1]
