"""`eval` and `demo` start a server and world processes: none of them may outlive the command, however it
ends. Found from outside: an `eval` stopped with SIGTERM left its server running (and planning nothing) for
good. Processes are found by a marker in their environment (child_processes)."""

import signal
import subprocess
import threading
import time

import pytest
from child_processes import marked_env, processes_with, read_line_containing, wait_gone

from bcssn_sim.run.processes import cli_command
from model.evaluation.result import EvalResult
from model.evaluation.table import format_table
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings


@pytest.mark.timeout(180)
@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
@pytest.mark.slow
def test_an_eval_stopped_mid_run_leaves_no_server_or_world_behind(stop):
    env, marker = marked_env()
    command = cli_command(
        "eval", "--planner", "constant-velocity", "--episodes", "400", "--worlds", "2", "--world-processes", "1",
        "--no-record",
    )  # fmt: skip
    run = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        read_line_containing(run, "bcssn-sim server on", timeout_s=120)
        deadline = time.monotonic() + 60.0
        while not processes_with(marker, "bcssn_sim.cli world") and time.monotonic() < deadline:
            time.sleep(0.2)
        assert processes_with(marker, "bcssn_sim.cli world"), "the eval started no world process"
        run.send_signal(stop)
        run.wait(timeout=60)
        assert wait_gone(marker, "bcssn_sim.cli serve", timeout_s=30.0) == []
        assert wait_gone(marker, "bcssn_sim.cli world", timeout_s=30.0) == []
    finally:
        for pid, _ in processes_with(marker):
            subprocess.run(["kill", "-9", str(pid)], check=False)


@pytest.mark.timeout(60)
def test_a_stop_asked_from_a_signal_handler_takes_no_lock_that_the_interrupted_wait_may_hold():
    """Found in CI (the test above, both signals, on a loaded machine): the server lived on after its SIGINT.
    py-spy showed its main thread in ``request_stop -> Event.set``, waiting for the Event's lock, called from the
    signal handler that had interrupted ``Event.wait`` in ``Server.wait`` while that same thread held the lock.
    That is the interleaving here: the lock is held (by this thread, as the interrupted wait held it) while the
    stop is asked; a request that waits for the lock never returns."""
    server = Server(ServerSettings(planner="constant-velocity"), make_planner("constant-velocity"))
    asker = threading.Thread(target=server.request_stop, daemon=True)
    waiter = threading.Thread(target=server.wait, daemon=True)
    with server._stop._cond:  # threading.Event's lock, which Event.wait holds between its waits
        asker.start()
        asker.join(timeout=10)
        assert not asker.is_alive(), "request_stop waited for the lock that the interrupted thread holds"
    waiter.start()
    waiter.join(timeout=10)
    assert not waiter.is_alive(), "wait() did not return after the stop was asked"


@pytest.mark.timeout(240)
@pytest.mark.slow
def test_a_long_eval_keeps_what_it_finished_readable_while_it_runs_and_after_it_is_killed(tmp_path):
    """Found from outside: an eval of 100 miles (hours here) that is stopped leaves nothing; the JSON came at
    the end only. Now the finished prefix of episodes is written as it goes, marked incomplete."""
    env, marker = marked_env()
    out = tmp_path / "eval.json"
    command = cli_command(
        "eval", "--planner", "constant-velocity", "--safety", "--episodes", "400", "--worlds", "2",
        "--world-processes", "1", "--no-record", "--json", str(out),
    )  # fmt: skip
    run = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    try:
        deadline = time.monotonic() + 150.0
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.5)
        assert out.exists(), "no partial result within 150 s"
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=60)
        partial = EvalResult.read(out)
        assert not partial.complete
        assert partial.planner == "constant-velocity+safety"  # the server's name for it, as the final result has
        assert [e.episode_id for e in partial.episodes] == list(range(len(partial.episodes)))
        assert 0 < len(partial.episodes) < 400 and partial.miles == pytest.approx(
            sum(e.miles for e in partial.episodes)
        )
        assert "INCOMPLETE" in format_table(partial)
    finally:
        for pid, _ in processes_with(marker):
            subprocess.run(["kill", "-9", str(pid)], check=False)


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_a_server_that_cannot_start_is_one_line_after_its_own_error_not_a_traceback(tmp_path):
    """Found from outside: `eval --checkpoint MISSING` printed the server's clear error, then a traceback."""
    command = cli_command(
        "eval", "--planner", "network", "--checkpoint", str(tmp_path / "none.safetensors"), "--episodes", "1",
        "--no-record",
    )  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=100)
    assert done.returncode == 2
    assert "no checkpoint at" in done.stderr and "bcssn-sim: the server exited with code 2 before" in done.stderr
    assert "Traceback" not in done.stderr
