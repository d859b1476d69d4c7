"""Zenoh sessions are closed by their owners' context managers, on every path, errors included: a session left
open keeps its non-daemon callback thread, and with it the process, alive. Nothing closes them behind the
owners' backs at interpreter exit (no private ``threading._register_atexit`` hook)."""

import subprocess
import sys
import textwrap

import pytest

from bridge.endpoints import free_endpoint
from bridge.session import open_session
from server.settings import ServerSettings, is_ready_line

EXIT_WITHIN_S = 60.0  # generous: a hung process never exits, a loaded 2-core machine is only slow


def run_python(source: str) -> subprocess.CompletedProcess[str]:
    """Run ``source`` in a fresh interpreter; a process that does not exit in time fails the test."""
    try:
        return subprocess.run(
            [sys.executable, "-c", textwrap.dedent(source)], capture_output=True, text=True, timeout=EXIT_WITHIN_S
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"the process did not exit within {EXIT_WITHIN_S:.0f} s: a Zenoh session was left open")


def test_importing_the_session_module_registers_no_exit_hook() -> None:
    done = run_python(
        """
        import threading
        before = len(threading._threading_atexits)
        import bridge.session, bridge.client
        print(len(threading._threading_atexits) - before)
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "0"


def test_an_exception_inside_the_with_block_still_closes_the_session_and_the_process_exits() -> None:
    done = run_python(
        f"""
        from bridge.session import open_session
        with open_session("peer", listen=["{free_endpoint()}"]) as session:
            session.declare_subscriber("bcssn/test/**", lambda sample: None)  # a callback: Zenoh's thread runs
            raise SystemExit(3)
        """
    )
    assert done.returncode == 3, done.stderr


def test_a_world_whose_handshake_fails_closes_its_session_and_its_process_exits() -> None:
    endpoint = free_endpoint()
    with open_session("router", listen=[endpoint]):  # a router that no bcssn-sim server is on
        done = run_python(
            f"""
            from bridge.client import ServerUnavailable, WorldClient
            from unity_protocol.messages import WorldHello
            client = WorldClient(
                WorldHello(world_id="alone"), connect=["{endpoint}"], query_timeout_s=0.5,
                reconnect_deadline_s=1.0, discovery_timeout_s=0.2,
            )
            try:
                client.connect()
            except ServerUnavailable as exc:
                print("unavailable:", exc)
                raise SystemExit(4)
            """
        )
    assert done.returncode == 4, done.stderr
    assert "no server at" in done.stdout


def test_the_ready_line_is_recognised_and_names_where_the_server_is() -> None:
    endpoint = free_endpoint()
    line = ServerSettings(listen=[endpoint]).ready_line("expert", "host-1", None)
    assert is_ready_line(line) and endpoint in line and "planner=expert id=host-1" in line
    assert "recording=" not in line
    assert not is_ready_line("Traceback (most recent call last):")
