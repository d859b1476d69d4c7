"""The server's settings: a plain model that the server takes as an argument. ``bcssn_sim.settings`` fills it
from ``BCSSN_*`` variables and ``serve``'s flags (generated from these fields), or from the settings file that
``eval`` hands its server."""

from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, FilePath

from bridge.endpoints import DEFAULT_ENDPOINT, check_endpoint
from model.planners.registry import DEFAULT_PLANNER
from model.planners.runtime import PlannerRuntime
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


Endpoint = Annotated[str, AfterValidator(check_endpoint)]


class ServerSettings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    listen: list[Endpoint] | None = Field(
        None,
        description=f"Zenoh endpoints the server listens on (default "
        f"{DEFAULT_ENDPOINT}; with connect: none; with a zenoh_config: the file's, or the default when it names "
        "none)",
    )
    connect: list[Endpoint] = Field(
        default_factory=list,
        description="join an existing Zenoh router network instead (the server becomes a peer)",
        json_schema_extra={"metavar": "ENDPOINT"},
    )
    planner: str = Field(DEFAULT_PLANNER, description="a planner name, plug-in or package.module:factory")
    checkpoint: Path | None = Field(
        None,
        description="passed to the planner's factory: a learned planner's weights (for bcssn: the shipped "
        "checkpoint by default), the .onnx file for onnx",
    )
    safety: bool = Field(
        False,
        description="check every plan for collisions and feasibility and replace failing ones by the expert's "
        "in-lane braking fallback (the planner's name gets '+safety')",
    )
    reference_planner: str | None = Field(
        None, description="also run this planner on every step and report ADE/FDE against it (e.g. expert)"
    )
    max_message_bytes: int = Field(DEFAULT_MAX_MESSAGE_BYTES, gt=0, description="largest message accepted, bytes")
    batch_window_ms: float = Field(1.0, ge=0, description="after the first request, wait this long for others to batch")
    planner_budget_ms: float = Field(
        2000.0, ge=0, description="a plan slower than this is answered planner_timeout; 0: no limit"
    )
    recording: bool = Field(True, description="record the session with Rerun")
    record: Path | None = Field(None, description="where to write the .rrd (default runs/<time>-<planner>.rrd)")
    record_wire: Path | None = Field(
        None,
        description="also log every hello, map, observation, action and refusal as the codec's bytes under this "
        "directory, one file per world and episode (server.wirelog), for replan and eval --from-log",
        json_schema_extra={"metavar": "DIR"},
    )
    viewer: Literal["none", "spawn", "web"] = Field(
        "none", description="show the session live: spawn a native viewer, serve a web viewer on 127.0.0.1, or none"
    )
    server_id: str | None = Field(None, description="this server's id on the mesh (default: host-pid-random)")
    zenoh_config: FilePath | None = Field(
        None,
        description="a Zenoh JSON5 config (TLS, user/password, ACL) that our "
        "mode, endpoints and scouting settings are laid over",
    )
    idle_timeout_s: float = Field(
        60.0, gt=0, description="a world without a liveliness token is forgotten after this long without a message"
    )
    hello_grace_s: float = Field(
        10.0,
        gt=0,
        description="a world without a liveliness token that has sent no map this long after its hello is forgotten "
        "(at most idle_timeout_s)",
    )
    serve_unscoped: bool | None = Field(
        None,
        description="also answer the 1.0 unscoped keys (default: when this server is the router, i.e. without connect)",
    )
    unscoped_hello: bool | None = Field(
        None,
        description="accept the 1.0 hello (a WorldHello as the payload of a query on bcssn/v1/server/info, a key "
        "that no ACL can confine to one world); default: on unless the zenoh_config enables access control, and "
        "never with an ACL. Worlds say hello on their own bcssn/v1/world/{id}/.../hello keys either way",
    )
    report_load: bool | None = Field(
        None,
        description="ServerInfo tells how many worlds are registered (capability load), for discovery to pick the "
        "least-loaded server; default: on unless the zenoh_config enables access control (then the count would tell "
        "each world when the others come and go)",
    )
    max_worlds: int = Field(
        1024, gt=0, description="worlds registered at once, in total; a hello past it is refused rate_limited"
    )
    world_pending: int = Field(
        16, gt=0, description="messages of one world (or of the shared server/info keys) waiting in the inbox at once"
    )
    world_messages_per_s: float = Field(
        1000.0, gt=0, description="messages per second one world may send (a burst of one second's worth)"
    )
    world_bytes_per_s: int = Field(
        32 * 1024 * 1024,
        gt=0,
        description="bytes per second one world may send (a burst of one second's worth, at least one largest message)",
    )
    inbox_messages: int = Field(8192, gt=0, description="messages waiting in the server's inbox at once, all worlds")
    inbox_bytes: int = Field(
        256 * 1024 * 1024, gt=0, description="payload bytes waiting in the server's inbox at once, all worlds"
    )

    @property
    def listen_endpoints(self) -> list[str] | None:
        """What the session listens on: the given endpoints; else nothing for a peer of a network (connect);
        else the default endpoint, unless a Zenoh config file is given (None: the file's own endpoints, or the
        loopback default when it names none: ``bridge.session.zenoh_config``). Never Zenoh's all-interfaces
        default."""
        if self.listen is not None:
            return self.listen
        if self.connect:  # a peer of a router network needs no listener of its own: open none
            return []
        return None if self.zenoh_config is not None else [DEFAULT_ENDPOINT]

    @property
    def zenoh_mode(self) -> str:
        """Router by default; a peer of the given routers with ``connect`` (how servers scale out on a mesh)."""
        return "peer" if self.connect else "router"

    def ready_line(self, planner: str, server_id: str, recording: Path | None) -> str:
        """``serve``'s ready line: where it is reachable, its planner, its id and its recording, if any."""
        where = self.connect or self.listen_endpoints or [f"the endpoints of {self.zenoh_config}"]
        line = f"{READY_PREFIX} {', '.join(where)} planner={planner} id={server_id}"
        return line + (f" recording={recording}" if recording is not None else "")


class ServedSettings(BaseModel):
    """What ``serve --settings FILE`` reads: a server's settings and its planner's runtime, as a parent process
    (``eval``, ``demo``) hands them to the server it starts."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    server: ServerSettings
    planner_runtime: PlannerRuntime
