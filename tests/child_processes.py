"""Finding the processes a test started, however deep: each test gives its command a marker in the
environment, which every descendant inherits, and looks for it in /proc (Linux). And the ``demo`` command
that tests start as a child."""

from __future__ import annotations

import os
import select
import subprocess
import time
import uuid
from pathlib import Path

from bcssn_sim.run.processes import cli_command

MARKER = "BCSSN_TEST_PROCESS_MARKER"


def demo_command(planner: str, scenario: str, episodes: int, *flags: str) -> list[str]:
    """``bcssn-sim demo`` of ``episodes`` episodes of ``scenario`` driven by ``planner``, as a child process."""
    return cli_command("demo", "--planner", planner, "--scenario", scenario, "--episodes", str(episodes), *flags)


def marked_env() -> tuple[dict[str, str], str]:
    """A copy of this environment with a fresh marker; (env, marker)."""
    marker = uuid.uuid4().hex
    return {**os.environ, MARKER: marker, "PYTHONUNBUFFERED": "1"}, marker


def processes_with(marker: str, name: str = "") -> list[tuple[int, str]]:
    """(pid, command line) of the live processes whose environment holds ``marker`` and whose command
    line contains ``name``."""
    found = []
    needle = f"{MARKER}={marker}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if needle in environ.split(b"\0") and name in cmdline and state != "Z":
            found.append((int(entry.name), cmdline.strip()))
    return found


def wait_gone(marker: str, name: str, timeout_s: float = 20.0) -> list[tuple[int, str]]:
    """Poll until no marked ``name`` process is left (a stopped child takes a moment); those left then."""
    deadline = time.monotonic() + timeout_s
    while (left := processes_with(marker, name)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def read_line_containing(process: subprocess.Popen[str], text: str, timeout_s: float, stderr: bool = False) -> str:
    """The first line of the process's stdout (or stderr) that contains ``text``; raises AssertionError on
    timeout or end of output, with what it read."""
    stream = process.stderr if stderr else process.stdout
    assert stream is not None
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        readable, _, _ = select.select([stream], [], [], max(0.0, deadline - time.monotonic()))
        if not readable:
            break
        line = stream.readline()
        if not line:
            break
        if text in line:
            return line.strip()
        seen.append(line.rstrip())
    raise AssertionError(f"no line with {text!r} within {timeout_s} s; read: {seen[-20:]}")
