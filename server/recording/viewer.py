"""Rerun viewer processes on 127.0.0.1: the native viewer, the web viewer (gRPC proxy + HTTP), their URLs.

Every viewer is the ``rerun`` binary of the rerun-sdk wheel, started with ``--bind 127.0.0.1`` (the SDK's
own ``rr.spawn`` and web-viewer server bind every interface and take no address), run directly rather
than through the wheel's ``rerun`` Python script, which would put a second process between us and it.

A web viewer belongs to the process that started it and must not outlive it: ``ViewerProcess`` stops
it on ``stop()``, at interpreter exit (also after an exception or Ctrl-C), and, through Linux's
parent-death signal (server.children), when that process is killed; start viewers from a thread that lives
as long as they should (the main thread, as ``serve`` and ``replay`` do). A native viewer is a window for a
person: it is started detached and stays open.

The web viewer opens the recording only with its gRPC proxy in the URL (``?url=rerun+http://.../proxy``);
the bare ``http://127.0.0.1:PORT/`` is Rerun's welcome page. ``web_viewer_url`` is that URL.
"""

from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import time
import urllib.parse
from pathlib import Path
from typing import Literal, get_args

from bridge.endpoints import free_port
from server.children import tied as tied_to_us

Viewer = Literal["none", "spawn", "web"]
VIEWERS: tuple[str, ...] = get_args(Viewer)
STOP_TIMEOUT_S = 10.0


class ViewerError(RuntimeError):
    """A viewer process could not be started (missing binary, port taken, exited early)."""


def rerun_binary() -> str:
    """The ``rerun`` binary: ``RERUN_CLI_PATH``, else the one inside the rerun-sdk wheel, else ``rerun`` on PATH."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        if not Path(override).is_file():
            raise ViewerError(f"RERUN_CLI_PATH={override} is not a file")
        return override
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        bundled = Path(spec.origin).with_name("rerun")
        if bundled.is_file():
            return str(bundled)
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError("the `rerun` binary (rerun-sdk wheel) is neither in the rerun_cli package nor on PATH")
    return found


def listening(port: int) -> bool:
    """Whether 127.0.0.1:``port`` accepts TCP connections now."""
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
        return True
    except OSError:
        return False


def grpc_url(grpc_port: int) -> str:
    """The gRPC proxy on 127.0.0.1 that SDKs log to and viewers read from."""
    return f"rerun+http://127.0.0.1:{grpc_port}/proxy"


def web_viewer_url(web_port: int, grpc_port: int) -> str:
    """The URL that opens the web viewer on the gRPC proxy, both on 127.0.0.1."""
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(grpc_url(grpc_port), safe='')}"


class ViewerProcess:
    """One ``rerun`` child process in its own process group.

    ``tied``: stopped by ``stop()``, at interpreter exit and (where ``setpriv`` exists) when this
    process dies; untied, it is detached and left running (a native viewer window). ``show_output``:
    its stdout and stderr go to ours (else nowhere).
    """

    def __init__(self, args: list[str], *, tied: bool = True, show_output: bool = False) -> None:
        command = tied_to_us([rerun_binary(), *args]) if tied else [rerun_binary(), *args]
        self.args = args
        output = None if show_output else subprocess.DEVNULL
        try:
            self.process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=output,
                stderr=output,
                # Its own group: a Ctrl-C meant for us does not reach it before we have flushed into it.
                start_new_session=True,
            )
        except OSError as exc:
            raise ViewerError(f"could not start {command[0]}: {exc}") from exc
        self._tied = tied
        if tied:
            atexit.register(self.stop)

    @property
    def pid(self) -> int:
        return self.process.pid

    def wait_listening(self, *ports: int, timeout_s: float = 30.0) -> None:
        """Wait until every port accepts connections; raise ViewerError if the process exits first or time runs out."""
        deadline = time.monotonic() + timeout_s
        while not all(listening(port) for port in ports):
            if self.process.poll() is not None:
                self.stop()
                raise ViewerError(
                    f"rerun {' '.join(self.args)} exited with code {self.process.returncode} "
                    f"(is a port of {ports} in use?)"
                )
            if time.monotonic() > deadline:
                self.stop()
                raise ViewerError(f"rerun {' '.join(self.args)} is not listening on 127.0.0.1:{ports}")
            time.sleep(0.05)

    def wait(self) -> int:
        """Block until the process exits; its exit code."""
        return self.process.wait()

    def stop(self) -> None:
        """SIGTERM to the process group, SIGKILL after STOP_TIMEOUT_S. Idempotent."""
        if self._tied:
            atexit.unregister(self.stop)
        if self.process.poll() is None:
            _signal_group(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                _signal_group(self.process.pid, signal.SIGKILL)
                self.process.wait()


def _signal_group(pid: int, signum: signal.Signals) -> None:
    try:
        os.killpg(pid, signum)
    except ProcessLookupError:  # it exited between poll() and here
        pass


class WebViewer:
    """``rerun --serve-web`` on 127.0.0.1: a gRPC proxy (``grpc_port``) and the web viewer (``web_port``).

    ``sources``: files (or URLs) the proxy serves from the start, e.g. the .rrd a replay shows; without
    any, SDKs stream into the proxy (``rr.GrpcSink(grpc_url(grpc_port))``). Returns once both listen.
    """

    def __init__(self, sources: tuple[str, ...] = (), web_port: int | None = None) -> None:
        self.grpc_port = free_port()
        self.web_port = free_port() if web_port is None else web_port
        args = ["--serve-web", "--bind", "127.0.0.1", "--port", str(self.grpc_port)]
        args += ["--web-viewer-port", str(self.web_port), *sources]
        self.process = ViewerProcess(args, tied=True)
        self.process.wait_listening(self.grpc_port, self.web_port)
        self.url = web_viewer_url(self.web_port, self.grpc_port)

    def stop(self) -> None:
        self.process.stop()


def ensure_native_viewer(port: int) -> None:
    """A native viewer listening on 127.0.0.1:``port``: the one already there (as ``rr.spawn`` reuses it), or a new,
    detached one that stays open after the recording ends."""
    if listening(port):
        return
    viewer = ViewerProcess(["--bind", "127.0.0.1", "--port", str(port), "--expect-data-soon"], tied=False)
    viewer.wait_listening(port)


def open_viewer(path: Path | str, web: bool = False, web_port: int = 9090) -> int:
    """Show an .rrd in the native viewer, or serve it to a browser on 127.0.0.1; blocks until it is closed
    (web: until Ctrl-C), and leaves no viewer process behind."""
    if not web:
        viewer = ViewerProcess([str(path)], tied=True, show_output=True)  # e.g. "no display" is for the user
    else:
        served = WebViewer((str(path),), web_port=web_port)
        viewer = served.process
        # stdout: the one line to open; the child's own log (with a URL of its own) is not shown.
        print(f"rerun web viewer: {served.url} (Ctrl-C to stop)", flush=True)
    try:
        return viewer.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.stop()
