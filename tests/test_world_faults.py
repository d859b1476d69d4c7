"""The project's world against a server that dies: it keeps retrying with backoff and finishes its schedule
when the server comes back; when the server stays away past its deadline it writes what it finished and
exits with a clear message."""

import json
import signal
import subprocess
import sys
import time

import pytest

from bcssn_sim.run.processes import constant_velocity_serve_command, start_server
from bridge.endpoints import free_endpoint

pytestmark = pytest.mark.slow  # each test waits out a server that is gone (45 s, or past a retry deadline)


def serve(endpoint: str) -> subprocess.Popen:
    return start_server(constant_velocity_serve_command(endpoint))[0]


def world(endpoint: str, episodes: int, json_path, retry_deadline_s: float) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bcssn_sim.cli",
            "world",
            "--connect",
            endpoint,
            "--scenario",
            "lead_brake",
            "--episodes",
            str(episodes),
            "--json",
            str(json_path),
            "--no-progress",
            "--retry-deadline",
            str(retry_deadline_s),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )


def kill(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGKILL)
        process.wait()


def test_a_server_killed_mid_episode_and_back_45_s_later_and_the_world_finishes(tmp_path):
    endpoint = free_endpoint()
    server = serve(endpoint)
    runner = world(endpoint, 30, tmp_path / "world.json", retry_deadline_s=120)
    try:
        time.sleep(4.0)  # into the schedule: 30 episodes of 150 steps take well over 10 s even on an idle machine
        kill(server)
        time.sleep(45.0)
        assert runner.poll() is None, "the world must wait for its server, not give up"
        server = serve(endpoint)
        assert runner.wait(timeout=300) == 0, runner.stderr.read()
        summary = json.loads((tmp_path / "world.json").read_text())
        assert len(summary["episodes"]) == 30
    finally:
        kill(runner)
        kill(server)


def test_a_world_whose_server_never_returns_writes_what_it_finished_and_says_so(tmp_path):
    endpoint = free_endpoint()
    server = serve(endpoint)
    runner = world(endpoint, 200, tmp_path / "world.json", retry_deadline_s=3)
    try:
        time.sleep(15.0)  # a few episodes in (one is about 10 s of simulated time, about 1 s here)
        kill(server)
        assert runner.wait(timeout=120) == 3
        message = runner.stderr.read()
        assert "gave up after 3 s without a server" in message and "episodes finished" in message
        summary = json.loads((tmp_path / "world.json").read_text())
        assert 1 <= len(summary["episodes"]) < 200
    finally:
        kill(runner)
        kill(server)
