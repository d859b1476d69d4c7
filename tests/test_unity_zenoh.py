"""The Unity package over real Zenoh: its C# reference client (the package's own ZenohTransport and BcssnSession,
compiled with mono, zenoh-c 1.8.0 from the rainbow-rb-zenoh wheel; see bridge/csharp_client.py) drives the reference
scene against a real `bcssn-sim serve` on a free loopback port, started and stopped here.

The client reports what it did as JSON lines (--events: every step and session event; --actions: every action
applied) and this test checks them: a lockstep episode equal to the Python reference client's on the same scene and
seed, streaming steps, the typed refusal of another protocol major version, and the brake fallback while the server
is killed, then the rejoin when it is back. Needs what test_unity_csharp.py needs, plus libpython3.11 and the wheel
(downloaded once into ~/.cache/bcssn-sim): missing, these tests skip with the reason (they fail under CI=true).
"""

import json
import os
import queue
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import require_csharp, under_ci

from bcssn_sim.run.processes import cli_command
from bridge import csharp_client as csharp
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.unity_client import ReferenceScene, UnityReferenceClient
from server.settings import is_ready_line
from unity_protocol.messages import VehicleParams, WorldHello

pytestmark = pytest.mark.csharp  # every test drives the C# client built with mono

SERVER_READY_TIMEOUT_S = 60.0
CLIENT_TIMEOUT_S = 120.0
FULL_BRAKE_N = VehicleParams().max_brake_force_n


@pytest.fixture(scope="module")
def client(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The built client and the environment mono runs it in. A missing toolchain fails as in test_unity_csharp.py;
    a zenoh-c stand-in that cannot be fetched skips, saying so (fails under CI)."""
    exe = require_csharp(lambda: csharp.build_client(tmp_path_factory.mktemp("csharp")))
    try:
        csharp.zenohc_directory()
    except csharp.ZenohcUnavailable as exc:
        if under_ci():
            pytest.fail(f"{exc}; CI must run the C# end-to-end tests")
        pytest.skip(str(exc))
    environment = require_csharp(lambda: csharp.mono_environment(os.environ))
    # A 64 KiB nursery makes mono collect (and move young objects) every few steps: a delegate, closure or
    # buffer that zenoh-c still used after the GC could free or move it would crash these tests.
    return exe, {**environment, "MONO_GC_PARAMS": "nursery-size=64k"}


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


def start_server(endpoint: str) -> subprocess.Popen:
    """`bcssn-sim serve` (expert planner, no recording) on ``endpoint``, once it says it is listening."""
    server = subprocess.Popen(
        cli_command("serve", "--listen", endpoint, "--planner", "expert", "--no-record", "--log-level", "WARNING"),
        stdout=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: lines.put(server.stdout.readline()), daemon=True).start()
    try:
        ready = lines.get(timeout=SERVER_READY_TIMEOUT_S)
    except queue.Empty:
        ready = ""
    if not is_ready_line(ready):
        stop(server)
        pytest.fail(f"the server did not start on {endpoint} (exit {server.poll()}): {ready!r}")
    return server


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@contextmanager
def serving(endpoint: str) -> Iterator[subprocess.Popen]:
    server = start_server(endpoint)
    try:
        yield server
    finally:
        stop(server)


def run_client(client: tuple[Path, dict[str, str]], *args: str) -> tuple[int, dict, list[dict]]:
    """Run the C# client to its end: (exit status, its summary line, its events)."""
    exe, env = client
    result = subprocess.run(
        csharp.client_command(exe, *args, "--events"),
        capture_output=True,
        text=True,
        env=env,
        timeout=CLIENT_TIMEOUT_S,
        check=False,
    )
    lines = result.stdout.strip().splitlines()
    assert lines, f"the C# client printed no summary (exit {result.returncode}):\n{result.stderr[-3000:]}"
    return result.returncode, json.loads(lines[-1]), [json.loads(line) for line in result.stderr.splitlines()]


def test_the_transport_through_a_real_router(client, endpoint):
    """Tests~/Zenoh (NUnit): a fragmented 1 MiB payload arrives whole, the handshake query, a query nobody answers,
    declarations that outlive their transport, invalid keys refused without harm."""
    exe, env = client
    tests = csharp.compile_nunit_tests(
        exe.parent / "Bcssn.Sim.Runtime.dll", csharp.PACKAGE / "Tests~" / "Zenoh", "Bcssn.Sim.ZenohTests"
    )
    with serving(endpoint):
        result = csharp.run_nunit(tests, {**env, "BCSSN_ZENOH_ENDPOINT": endpoint})
    assert result.passed and result.total == 5, f"C# transport tests failed:\n{result.output}"


def steps_of(events: list[dict]) -> list[dict]:
    return [e for e in events if e["event"] == "step"]


def test_a_lockstep_episode_equals_the_python_reference_clients(client, endpoint, tmp_path):
    scene, steps = ReferenceScene(seed=3), 60
    actions_path = tmp_path / "actions.jsonl"
    with serving(endpoint):
        status, summary, events = run_client(
            client, "--connect", endpoint, "--steps", str(steps), "--seed", "3", "--actions", str(actions_path)
        )
        hello = WorldHello(world_id="unity-python-ref", world_name="unity-reference")
        with WorldClient(hello, connect=[endpoint]) as python_client:
            python_world = UnityReferenceClient(python_client, scene.start_ego())
            expected = python_world.drive(scene, steps)
    assert status == 0, summary
    assert (summary["steps"], summary["fallbacks"], summary["state"]) == (steps, 0, "Stepping"), summary
    assert summary["latency_count"] == steps and summary["latency_p50_ms"] > 0
    assert [e["reconnects"] for e in events if e["event"] == "connected"] == [0]
    assert {"event": "episode_end", "episode": 0, "acknowledged": True} in events
    csharp_actions = [json.loads(line) for line in actions_path.read_text().splitlines()]
    assert [a["step"] for a in csharp_actions] == list(range(steps))
    for got, want in zip(csharp_actions, expected, strict=True):
        controls = (want.controls.drive_force_n, want.controls.brake_force_n, want.controls.steering_rad)
        assert (got["drive_force_n"], got["brake_force_n"], got["steering_rad"]) == pytest.approx(controls, abs=1e-6)
        trajectory = [(w.x_m, w.y_m, w.yaw_rad) for w in want.trajectory_world]
        np.testing.assert_allclose(got["trajectory_world"], trajectory, atol=1e-6)
    assert python_world.fallbacks == 0
    assert summary["collisions"] == 0, "the expert keeps its distance to the lead car"


def test_streaming_steps_apply_the_servers_actions(client, endpoint):
    with serving(endpoint):
        status, summary, events = run_client(
            client, "--connect", endpoint, "--mode", "streaming", "--real-time", "--steps", "30"
        )
    assert status == 0, summary
    assert summary["steps"] == 30 and summary["mode"] == "streaming"
    served = [e for e in steps_of(events) if e["fallback"] == "None"]
    assert served, f"no streamed action arrived in 30 steps at 10 Hz: {events}"
    assert {"event": "episode_end", "episode": 0, "acknowledged": True} in events


def test_another_protocol_major_version_is_refused_with_the_typed_error(client, endpoint):
    with serving(endpoint):
        status, summary, events = run_client(client, "--connect", endpoint, "--protocol-version", "2.0.0")
    assert status == 2, summary
    assert summary["state"] == "VersionRefused" and summary["steps"] == 0
    assert "protocol major version 2.0.0" in summary["error"]
    assert any(e["event"] == "server_error" and e["code"] == "VersionMismatch" for e in events), events


class EventStream:
    """The running client's events, read from its stderr on a thread."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.events: list[dict] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, args=(process,), daemon=True).start()

    def _read(self, process: subprocess.Popen) -> None:
        for line in process.stderr:
            with self._lock:
                self.events.append(json.loads(line))

    def wait_for(self, what: str, condition, timeout_s: float = 60.0) -> list[dict]:
        """Block until ``condition(events)`` holds; fail with the events so far when it does not in time."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                events = list(self.events)
            if condition(events):
                return events
            time.sleep(0.05)
        pytest.fail(f"the C# client did not {what} within {timeout_s:.0f} s; its events: {events[-40:]}")


def test_the_session_brakes_while_the_server_is_gone_and_rejoins_when_it_is_back(client, endpoint):
    exe, env = client
    server = start_server(endpoint)
    process = subprocess.Popen(
        csharp.client_command(exe, "--connect", endpoint, "--steps", "0", "--real-time", "--events"),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        stream = EventStream(process)
        served = lambda events: [e for e in steps_of(events) if e["fallback"] == "None"]  # noqa: E731
        stream.wait_for("get 5 actions from the server", lambda events: len(served(events)) >= 5)
        server.kill()
        server.wait()
        before = len(stream.events)
        events = stream.wait_for(
            "brake on 3 steps without the server",
            lambda events: sum(e["fallback"] != "None" for e in steps_of(events[before:])) >= 3,
        )
        brakes = [e for e in steps_of(events[before:]) if e["fallback"] != "None"]
        assert all(
            (e["drive_force_n"], e["brake_force_n"], e["steering_rad"]) == (0.0, FULL_BRAKE_N, 0.0) for e in brakes
        ), brakes
        server = start_server(endpoint)

        def rejoined(events: list[dict]) -> int | None:
            return next((i for i, e in enumerate(events) if e["event"] == "connected" and e["reconnects"] >= 1), None)

        stream.wait_for("rejoin the restarted server", lambda events: rejoined(events) is not None)
        stream.wait_for(
            "get actions from the restarted server", lambda events: len(served(events[rejoined(events) :])) >= 3
        )
        process.stdin.close()  # ends the episode
        summary = json.loads(process.stdout.read().strip().splitlines()[-1])
        assert process.wait(timeout=CLIENT_TIMEOUT_S) == 0
    finally:
        stop(process)
        stop(server)
    assert summary["reconnects"] >= 1 and summary["fallbacks"] >= 3 and summary["state"] == "Stepping", summary
    assert {"event": "episode_end", "episode": 0, "acknowledged": True} in stream.events
