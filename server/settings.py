"""Server settings (pydantic-settings): ``BCSSN_*`` environment variables, and over them the flags of
``bcssn-sim serve`` that were given (a flag left out leaves the environment's value, or the default here)."""

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from bridge.endpoints import DEFAULT_ENDPOINT
from model.planners.registry import DEFAULT_PLANNER
from unity_protocol.codec import DEFAULT_MAX_MESSAGE_BYTES

READY_PREFIX = "bcssn-sim server on"
"""How ``serve``'s one line on stdout starts once its session is open (a parent process waits for it)."""


def is_ready_line(line: str) -> bool:
    """True for the line ``serve`` prints when it is ready (see ``ServerSettings.ready_line``)."""
    return line.startswith(READY_PREFIX)


def ready_line_planner(line: str) -> str:
    """The planner's name in a ready line (``planner=NAME``, see ``ServerSettings.ready_line``)."""
    for field in line.split():
        if field.startswith("planner="):
            return field.removeprefix("planner=")
    raise ValueError(f"no planner= in the ready line {line!r}")


class ServerSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BCSSN_", extra="forbid")

    listen: list[str] | None = Field(
        None,
        description=f"Zenoh endpoints the server listens on (default "
        f"{DEFAULT_ENDPOINT}; with connect or a zenoh_config: none of ours)",
    )
    connect: list[str] = Field(
        default_factory=list, description="join an existing Zenoh router network instead (the server becomes a peer)"
    )
    planner: str = Field(DEFAULT_PLANNER, description="a planner name, plug-in or package.module:factory")
    checkpoint: Path | None = None
    safety: bool = Field(False, description="wrap the planner in the safety layer")
    max_message_bytes: int = Field(DEFAULT_MAX_MESSAGE_BYTES, gt=0)
    batch_window_ms: float = Field(1.0, ge=0, description="after the first request, wait this long for others to batch")
    planner_budget_ms: float = Field(
        2000.0, ge=0, description="a plan slower than this is answered planner_timeout; 0: no limit"
    )
    recording: bool = Field(True, description="record the session with Rerun")
    record: Path | None = Field(None, description="where to write the .rrd (default runs/<time>-<planner>.rrd)")
    viewer: Literal["none", "spawn", "web"] = "none"
    server_id: str | None = Field(None, description="this server's id on the mesh (default: host-pid-random)")
    zenoh_config: Path | None = Field(
        None,
        description="a Zenoh JSON5 config (TLS, user/password, ACL) that our "
        "mode, endpoints and scouting settings are laid over",
    )
    idle_timeout_s: float = Field(
        60.0, gt=0, description="a world without a liveliness token is forgotten after this long without a message"
    )
    serve_unscoped: bool | None = Field(
        None,
        description="also answer the 1.0 unscoped keys (default: when this server is the router, i.e. without connect)",
    )

    @property
    def listen_endpoints(self) -> list[str] | None:
        """What the session listens on: the given endpoints; else the default endpoint, unless the server joins
        a network (connect) or a Zenoh config file names its own (None: leave the file's as they are)."""
        if self.listen is not None:
            return self.listen
        return None if self.connect or self.zenoh_config is not None else [DEFAULT_ENDPOINT]

    @property
    def zenoh_mode(self) -> str:
        """Router by default; a peer of the given routers with ``connect`` (how servers scale out on a mesh)."""
        return "peer" if self.connect else "router"

    def ready_line(self, planner: str, server_id: str, recording: Path | None) -> str:
        """``serve``'s ready line: where it is reachable, its planner, its id and its recording, if any."""
        where = self.connect or self.listen_endpoints or [f"the endpoints of {self.zenoh_config}"]
        line = f"{READY_PREFIX} {', '.join(where)} planner={planner} id={server_id}"
        return line + (f" recording={recording}" if recording is not None else "")
