"""Zenoh session set-up shared by both ends of the wire: explicit endpoints, multicast scouting off."""

import json
import threading
from pathlib import Path
from types import TracebackType

import zenoh

from bridge.endpoints import DEFAULT_ENDPOINT

FILE_KEYS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
    "transport/auth/usrpwd/dictionary_file",
)
"""Paths in a Zenoh config that a relative value names relative to the config file (Zenoh itself would read
them relative to the working directory), so that a folder of configs can be copied anywhere."""
FRAME_MARGIN_BYTES = 64 * 1024
"""What a Zenoh message may carry beside its payload (key expression, encoding, attachment) under the
server's ``max_message_size``."""


def zenoh_config(
    mode: str,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: Path | None = None,
    max_message_bytes: int | None = None,
) -> zenoh.Config:
    """A Zenoh config: ``mode`` router | peer | client; endpoints like ``tcp/127.0.0.1:7447``.

    ``config_file``: a Zenoh JSON5 config (TLS certificates, user/password, access control, ...) that
    these settings are laid over: its own mode and endpoints are replaced by ours where we give them, and its
    relative file paths (``FILE_KEYS``) are read relative to the file. A router or peer whose file names no
    listen endpoints listens on ``DEFAULT_ENDPOINT`` (router) or nowhere (peer), never on Zenoh's default of
    every interface. Multicast scouting is off so that tests and demos on one machine never find each other by
    accident; shared memory is off (see below). ``max_message_bytes``: Zenoh drops any larger incoming message
    (plus ``FRAME_MARGIN_BYTES``) before reassembling it, where the default would take 1 GiB.
    """
    if config_file is not None and not Path(config_file).is_file():
        raise FileNotFoundError(f"Zenoh config {config_file} does not exist")
    config = zenoh.Config() if config_file is None else zenoh.Config.from_file(str(config_file))
    if config_file is not None:
        _resolve_paths(config, Path(config_file).resolve().parent)
    config.insert_json5("mode", json.dumps(mode))
    if listen is None and mode != "client" and not isinstance(json.loads(config.get_json("listen/endpoints")), list):
        listen = [DEFAULT_ENDPOINT] if mode == "router" else []  # the file names none: Zenoh's would be tcp/[::]
    if max_message_bytes is not None:
        config.insert_json5("transport/link/rx/max_message_size", json.dumps(max_message_bytes + FRAME_MARGIN_BYTES))
    config.insert_json5("scouting/multicast/enabled", "false")
    # Zenoh maps and locks the shared-memory pool (~20 MB) of every local process that sends it a large
    # message and never unmaps it (eclipse-zenoh/zenoh#2787): a server would grow by that much per world
    # process for good. Loopback TCP is fast enough for our messages, and SHM never crosses machines anyway.
    config.insert_json5("transport/shared_memory/enabled", "false")
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


def access_control_enabled(config_file: Path | None) -> bool:
    """Whether the Zenoh config file turns Zenoh's access control on."""
    if config_file is None:
        return False
    return json.loads(zenoh.Config.from_file(str(config_file)).get_json("access_control/enabled")) is True


def _resolve_paths(config: zenoh.Config, base: Path) -> None:
    for key in FILE_KEYS:
        value = json.loads(config.get_json(key))
        if isinstance(value, str) and value and not Path(value).is_absolute():
            config.insert_json5(key, json.dumps(str(base / value)))


def client_endpoints(connect: list[str] | None, config_file: Path | None) -> list[str] | None:
    """Where a client connects: ``connect``, else the config file's own endpoints (None), else the default."""
    return connect or (None if config_file is not None else [DEFAULT_ENDPOINT])


def open_session(
    mode: str,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: Path | None = None,
    max_message_bytes: int | None = None,
) -> zenoh.Session:
    """Open a session; raises ``zenoh.ZError`` when it cannot (e.g. the listen port is taken).

    The caller closes it, on every path: ``with open_session(...) as session:``, or an owner that is itself a
    context manager (``Server``, ``WorldClient``) and closes it when its block ends or its start fails.
    zenoh-python runs callbacks on a non-daemon thread that lives as long as the session, so a session left
    open keeps the process from exiting.
    """
    zenoh.try_init_log_from_env()  # RUST_LOG: Zenoh's logging (docs/server.md says which levels print secrets)
    return zenoh.open(zenoh_config(mode, listen, connect, config_file, max_message_bytes))


class SharedSession:
    """One client session for all the worlds of a process, opened when the first of them asks for it.

    Each world keeps its own key expressions, liveliness token and subscribers on it and undeclares only those
    when it ends or fails; the owner closes the session once every world is done. One session instead of one
    per world: one set of Zenoh threads and one TCP link to the router for the whole process.
    """

    def __init__(self, connect: list[str] | None = None, config_file: Path | None = None) -> None:
        self.connect = client_endpoints(connect, config_file)
        self.config_file = config_file
        self._session: zenoh.Session | None = None
        self._lock = threading.Lock()

    def get(self) -> zenoh.Session:
        """The session, opened on the first call; raises ``zenoh.ZError`` (and opens again next time) if it cannot."""
        with self._lock:
            if self._session is None:
                self._session = open_session("client", connect=self.connect, config_file=self.config_file)
            return self._session

    def close(self) -> None:
        with self._lock:
            if self._session is not None:
                self._session.close()
                self._session = None

    def __enter__(self) -> "SharedSession":
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
