"""The ``bcssn-sim`` child processes of a run: the command lines, their environment, a server started until
its ready line and stopped with SIGINT (a clean close: its recording gets its footer). Tied to this process
(``server.children.tied``), so that none outlives it however it dies."""

import os
import select
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bcssn_sim.run.config import RunConfig
from server.children import tied
from server.settings import ServedSettings, is_ready_line

SERVER_READY_TIMEOUT_S = 120.0


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "bcssn_sim.cli", *args]


SETTINGS_FILE = "server-settings.json"


def server_command(config: RunConfig, endpoint: str, scratch: Path, reference_planner: str | None = None) -> list[str]:
    """``serve`` with this run's server settings and planner runtime, handed explicitly in a file in ``scratch``
    (nothing through the environment), its figures written to ``scratch/server.json`` on exit."""
    settings = ServedSettings(
        server=config.server_settings(endpoint, reference_planner), planner_runtime=config.server_runtime()
    )
    (scratch / SETTINGS_FILE).write_text(settings.model_dump_json(indent=1))
    return cli_command(
        "serve",
        "--settings",
        str(scratch / SETTINGS_FILE),
        "--stats-json",
        str(scratch / "server.json"),
        "--log-level",
        "WARNING",
    )


def constant_velocity_serve_command(endpoint: str, log_level: str = "WARNING") -> list[str]:
    """``serve`` on ``endpoint`` with the constant-velocity planner and no recording: the server that tests
    and benchmarks run when the wire and the server, not a planner, are what they look at."""
    return cli_command(
        "serve", "--listen", endpoint, "--planner", "constant-velocity", "--no-record", "--log-level", log_level
    )


def child_env(**overrides: str) -> dict[str, str]:
    """This process's environment with ``overrides``, for a child (unbuffered, so that its lines come as they are
    written)."""
    env = {**os.environ, **overrides}
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@contextmanager
def serving(command: list[str], env: dict[str, str] | None = None) -> Iterator[str]:
    """Run a ``bcssn-sim serve`` command as a child process until the block ends (then SIGINT: a clean
    close, the recording gets its footer); yields the server's ready line, which it also prints."""
    server, ready = start_server(command, env=env or child_env())
    try:
        print(ready, flush=True)
        yield ready
    finally:
        _stop(server)


def start_server(command: list[str], **popen: Any) -> tuple[subprocess.Popen, str]:
    """Start a ``bcssn-sim serve`` command as a child (``popen``: more Popen arguments) and return it with its
    ready line once it printed it; a server that exits or says anything else first is stopped, and raises."""
    # SIGINT on our death: the clean close that writes the recording's footer, as _stop sends.
    server = subprocess.Popen(tied(command, "INT"), stdout=subprocess.PIPE, text=True, **popen)
    try:
        return server, _wait_ready(server)
    except BaseException:
        _stop(server)
        raise


class ServerStartError(RuntimeError):
    """The server child did not get ready: it exited (its own error is on stderr, above), stayed silent, or
    printed something other than its ready line."""


def _wait_ready(server: subprocess.Popen) -> str:
    """The server prints one line once its session is open; silence or anything else is a failed start."""
    assert server.stdout is not None, "started with stdout=PIPE"
    readable, _, _ = select.select([server.stdout], [], [], SERVER_READY_TIMEOUT_S)
    if not readable:
        raise ServerStartError(
            f"the server printed nothing within {SERVER_READY_TIMEOUT_S:.0f} s (exit code {server.poll()})"
        )
    line = server.stdout.readline()
    if not line:  # end of its output: it is exiting, and has said why on its stderr
        try:
            code: int | None = server.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            code = None
        raise ServerStartError(f"the server exited with code {code} before it was ready (its error is above)")
    if not is_ready_line(line):
        # Anything else on its stdout first (the web viewer's URL once was) is a server that broke the contract.
        raise ServerStartError(
            f"the server's first line was not its ready line (exit code {server.poll()}): {line.strip()!r}"
        )
    return line.strip()


def _stop(process: subprocess.Popen, timeout_s: float = 30.0) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
