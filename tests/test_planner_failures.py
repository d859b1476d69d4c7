"""A misbehaving planner cannot take the server down: deliberately broken plug-ins (tests/broken_planners.py,
loaded as ``broken_planners:FACTORY``) behind a real server on loopback. The worlds of the failing batch get
a typed planner_failed / planner_timeout, the log gets one line naming the planner and why, and every
world is served again afterwards."""

import dataclasses
import json
import logging
import signal
import subprocess
import sys
from pathlib import Path

import broken_planners
import pytest
from child_processes import demo_command
from test_server import client, wait_until
from test_unity_reference_client import straight_road, unity_world

from bridge.endpoints import free_endpoint
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings, is_ready_line
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import Action
from world.probe import probe_map, probe_observation

TESTS_DIR = Path(__file__).resolve().parent
GOOD_SPEED_MPS = 10.0
BAD_SPEED_MPS = broken_planners.TRIGGER_SPEED_MPS


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


def serve(endpoint: str, factory: str, budget_ms: float = 2000.0) -> Server:
    name = f"broken_planners:{factory}"
    return Server(ServerSettings(listen=[endpoint], planner=name, planner_budget_ms=budget_ms), make_planner(name))


def refusal(world, step: int, speed_mps: float) -> ProtocolError:
    with pytest.raises(ProtocolError) as refused:
        world.step(probe_observation(world.world_id, step, speed_mps))
    return refused.value


def planner_log_lines(caplog: pytest.LogCaptureFixture, planner: str) -> list[logging.LogRecord]:
    return [r for r in caplog.records if planner in r.getMessage()]


@pytest.mark.parametrize(
    "factory, planner, reason",
    [
        ("wrong_shape", "broken-wrong-shape", "returned shape (1, 12, 2) for a batch of 1, expected (1, 12, 3)"),
        ("nan", "broken-nan", "returned NaN or infinity in 1 of 1 plans"),
        ("raises", "broken-raises", "raised RuntimeError: deliberate failure (on two lines)"),
        ("not_an_array", "broken-not-an-array", "returned a dict that is not a numeric array"),
    ],
)
def test_a_failing_plan_is_refused_typed_and_everyone_is_served_after(endpoint, caplog, factory, planner, reason):
    caplog.set_level(logging.WARNING)
    with serve(endpoint, factory) as server, client(endpoint, "good") as good, client(endpoint, "bad") as bad:
        for world in (good, bad):
            world.send_map(probe_map(world.world_id))
        assert isinstance(good.step(probe_observation("good", 0, GOOD_SPEED_MPS)), Action)
        error = refusal(bad, 0, BAD_SPEED_MPS)
        assert error.code == ErrorCode.PLANNER_FAILED
        assert f"planner {planner!r} {reason}" in error.message
        assert wait_until(lambda: any(e.code == ErrorCode.PLANNER_FAILED for e in bad.errors))  # on its error key too
        assert isinstance(good.step(probe_observation("good", 1, GOOD_SPEED_MPS)), Action)
        assert isinstance(bad.step(probe_observation("bad", 1, GOOD_SPEED_MPS)), Action)
        assert server.worlds.get("bad").errors == 1
    lines = planner_log_lines(caplog, planner)
    assert len(lines) == 1 and reason in lines[0].getMessage()
    assert lines[0].exc_info is None and "\n" not in lines[0].getMessage()  # one line, no traceback


def test_a_plan_over_budget_is_a_timeout_and_the_server_answers_while_it_runs(endpoint, caplog):
    caplog.set_level(logging.WARNING)
    broken_planners.RELEASE_SLOW.clear()
    try:
        with serve(endpoint, "slow", budget_ms=300.0), client(endpoint, "good") as good, client(endpoint, "bad") as bad:
            for world in (good, bad):
                world.send_map(probe_map(world.world_id))
            assert isinstance(good.step(probe_observation("good", 0, GOOD_SPEED_MPS)), Action)
            error = refusal(bad, 0, BAD_SPEED_MPS)
            assert error.code == ErrorCode.PLANNER_TIMEOUT
            assert "planner 'broken-slow' took longer than its 300 ms budget for a batch of 1" in error.message
            # the abandoned call still runs: the next batch is answered at once, not queued behind it
            busy = refusal(good, 1, GOOD_SPEED_MPS)
            assert busy.code == ErrorCode.PLANNER_TIMEOUT and "is still in a call that overran" in busy.message
            broken_planners.RELEASE_SLOW.set()
            assert wait_until(lambda: _served(good, 2))
    finally:
        broken_planners.RELEASE_SLOW.set()
    assert all(r.exc_info is None for r in planner_log_lines(caplog, "broken-slow"))


def _served(world, step: int) -> bool:
    try:
        return isinstance(world.step(probe_observation(world.world_id, step, GOOD_SPEED_MPS)), Action)
    except ProtocolError as exc:
        assert exc.code == ErrorCode.PLANNER_TIMEOUT
        return False


def test_the_unity_reference_client_brakes_when_the_planner_fails(endpoint):
    with serve(endpoint, "nan"):
        world = unity_world(endpoint, "unity-nan")
        world.ego = dataclasses.replace(world.ego, velocity=world.ego.velocity * BAD_SPEED_MPS / 10.0)
        with world.client:
            world.send_map(straight_road(), route=["main"])
            action = world.step([])
    assert world.fallbacks == 1
    assert action.controls.brake_force_n == world.vehicle.max_brake_force_n and action.controls.drive_force_n == 0.0
    assert [e.code for e in world.client.errors] in ([], [ErrorCode.PLANNER_FAILED])  # the error key's copy may lag


def test_bcssn_sim_serve_with_a_failing_module_planner_logs_one_line(endpoint, tmp_path):
    """The CLI path: ``--planner module:factory`` imported from the current directory, nothing installed."""
    stderr_path = tmp_path / "serve.stderr"
    command = [
        sys.executable,
        "-m",
        "bcssn_sim.cli",
        "serve",
        "--planner",
        "broken_planners:raises",
        "--listen",
        endpoint,
        "--no-record",
        "--log-level",
        "WARNING",
    ]
    with stderr_path.open("w") as stderr:
        server = subprocess.Popen(command, cwd=TESTS_DIR, stdout=subprocess.PIPE, stderr=stderr, text=True)
    try:
        assert is_ready_line(server.stdout.readline()), stderr_path.read_text()
        with client(endpoint, "cli-world") as world:
            world.send_map(probe_map("cli-world"))
            assert refusal(world, 0, BAD_SPEED_MPS).code == ErrorCode.PLANNER_FAILED
            assert isinstance(world.step(probe_observation("cli-world", 1, GOOD_SPEED_MPS)), Action)
    finally:
        server.send_signal(signal.SIGINT)
        assert server.wait(timeout=30) == 0
    log = stderr_path.read_text()
    assert len([line for line in log.splitlines() if "broken-raises" in line]) == 1, log
    assert "Traceback" not in log and "deliberate failure (on two lines)" in log


@pytest.mark.slow
def test_the_mock_world_brakes_through_planner_failures_and_finishes_its_episode(tmp_path):
    """``demo`` with a planner that fails every 10th step: the world brakes on those steps, says how many."""
    result = subprocess.run(
        demo_command("broken_planners:flaky", "plain", 1, "--no-record", "--json", str(tmp_path / "m.json")),
        cwd=TESTS_DIR,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    record = json.loads((tmp_path / "m.json").read_text())
    braked = record["steps"] // broken_planners.FLAKY_PERIOD
    assert f"braked on {{'planner_failed': {braked}}} planner errors" in result.stderr
    # The result says it too, per episode and in all, and the table warns: braked steps are not the planner's.
    assert [episode["braked_steps"] for episode in record["episodes"]] == [braked]
    assert record["braked_steps"] == braked
    assert f"{braked} of {record['steps']} steps were braked by the world" in result.stdout
