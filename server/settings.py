"""Server settings (pydantic-settings: flags override ``BCSSN_*`` environment variables)."""

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from bridge.session import DEFAULT_ENDPOINT
from unity_protocol.codec import DEFAULT_MAX_MESSAGE_BYTES


class ServerSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BCSSN_", extra="forbid")

    listen: list[str] = Field(default_factory=lambda: [DEFAULT_ENDPOINT],
                              description="Zenoh endpoints the server's router listens on")
    connect: list[str] = Field(default_factory=list,
                               description="join an existing Zenoh router network instead (the server becomes a peer)")
    planner: str = "expert"
    checkpoint: Path | None = None
    max_message_bytes: int = Field(DEFAULT_MAX_MESSAGE_BYTES, gt=0)
    batch_window_ms: float = Field(1.0, ge=0, description="after the first request, wait this long for others to batch")
    planner_budget_ms: float = Field(2000.0, ge=0, description="a plan slower than this is answered planner_timeout; 0: no limit")
    record: Path | None = Field(None, description=".rrd path; None = no recording")
    viewer: Literal["none", "spawn", "web"] = "none"
    server_id: str = "bcssn-sim"

    @property
    def zenoh_mode(self) -> str:
        """Router by default; a peer of the given routers with ``connect`` (how servers scale out on a mesh)."""
        return "peer" if self.connect else "router"
