"""The viewer paths as a user runs them, as processes: the URL that `replay --web` prints opens the
recording, `serve` / `demo --viewer web` start, and no `rerun` process is left once they are gone
(stopped, killed, or finished). Processes are found by a marker in their environment (child_processes)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import urllib.parse
from pathlib import Path

import pytest
from child_processes import demo_command, marked_env, processes_with, read_line_containing, wait_gone
from test_recording import record_episode

from bcssn_sim.run.processes import cli_command
from bridge.endpoints import free_port
from server.recording import SessionRecorder, summarize_recording

RERUN_SCRIPT = Path(sys.executable).with_name("rerun")  # the wheel's CLI, as a user runs it
STARTUP_S = 120.0  # a loaded 2-core machine: waiting for a child, not timing it

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("viewer") / "session.rrd"
    with SessionRecorder(path=path, name="viewer-test") as recorder:
        record_episode(recorder, "w0", 0, 6, {}, range(0), True)
    return path


def _proxy_of(url: str) -> str:
    """The gRPC proxy a web viewer URL opens (``?url=rerun+http://127.0.0.1:PORT/proxy``)."""
    parts = urllib.parse.urlsplit(url)
    assert (parts.scheme, parts.hostname) == ("http", "127.0.0.1"), url
    query = urllib.parse.parse_qs(parts.query)
    assert "url" in query, f"{url} opens Rerun's welcome page, not the recording: it names no gRPC proxy"
    (proxy,) = query["url"]
    assert proxy.startswith("rerun+http://127.0.0.1:") and proxy.endswith("/proxy"), proxy
    return proxy


def _copy_from_proxy(proxy: str, copy: Path, steps: int) -> None:
    """What a viewer gets from the proxy, saved to ``copy`` until it holds ``steps`` steps."""
    import time

    saver = subprocess.Popen(
        [str(RERUN_SCRIPT), "--bind", "127.0.0.1", "--connect", proxy, "--save", str(copy)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if summarize_recording(copy).total_steps == steps:
                    return
            except Exception:  # not written yet
                pass
            assert time.monotonic() < deadline, f"the proxy {proxy} did not serve {steps} steps"
            time.sleep(0.3)
    finally:
        os.killpg(saver.pid, signal.SIGKILL)
        saver.wait(timeout=30)


def _interruptible() -> None:
    """Ctrl-C reaches a foreground process, whose SIGINT is at its default. A test suite started as a shell's
    background job (`make test &`, nohup) passes SIGINT on ignored, and Python then never raises
    KeyboardInterrupt: the replay child gets the default back, as a user's terminal gives it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_replay_web(path: Path, env: dict[str, str], web_port: int) -> tuple[subprocess.Popen[str], str]:
    """``bcssn-sim replay PATH --web`` as a user runs it; the process and the URL it prints."""
    replay = subprocess.Popen(
        cli_command("replay", str(path), "--web", "--web-port", str(web_port)),
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=_interruptible,
    )
    try:
        line = read_line_containing(replay, "http://", STARTUP_S)
    except BaseException:
        replay.kill()
        replay.wait(timeout=60)
        raise
    return replay, line[line.index("http://") :].split()[0]


def test_replay_web_prints_the_url_of_the_recording_and_leaves_no_viewer(recording: Path, tmp_path: Path) -> None:
    env, marker = marked_env()
    replay, url = start_replay_web(recording, env, free_port())
    try:
        _copy_from_proxy(_proxy_of(url), tmp_path / "served.rrd", 6)
    finally:
        replay.send_signal(signal.SIGTERM)  # as a supervisor or `kill` stops it
        replay.wait(timeout=60)
    assert wait_gone(marker, "rerun") == []


def test_serve_web_prints_its_ready_line_first_and_a_killed_server_leaves_no_viewer(tmp_path: Path) -> None:
    env, marker = marked_env()
    server = subprocess.Popen(
        cli_command(
            "serve",
            "--planner",
            "constant-velocity",
            "--viewer",
            "web",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--record",
            str(tmp_path / "serve.rrd"),
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        viewer_line = read_line_containing(server, "rerun web viewer:", STARTUP_S, stderr=True)
        _proxy_of(viewer_line.split("rerun web viewer:", 1)[1].split()[0])
        assert server.stdout is not None
        first = server.stdout.readline()
        assert first.startswith("bcssn-sim server on"), f"stdout's first line must be the ready line: {first!r}"
        assert processes_with(marker, "rerun"), "the web viewer child should be running"
    finally:
        server.kill()  # no chance to clean up: the viewer must go with it all the same
        server.wait(timeout=60)
    assert wait_gone(marker, "rerun") == []


@pytest.mark.slow
def test_demo_with_the_web_viewer_runs_and_leaves_no_viewer(tmp_path: Path) -> None:
    env, marker = marked_env()
    flags = ["--worlds", "1", "--viewer", "web", "--record", str(tmp_path / "demo.rrd")]
    demo = subprocess.run(
        demo_command("constant-velocity", "lead_brake", 1, *flags),
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    assert "rerun web viewer: http://127.0.0.1:" in demo.stderr
    assert wait_gone(marker, "rerun") == []
    assert summarize_recording(tmp_path / "demo.rrd").episodes[0].completed


def test_demo_says_what_the_server_printed_instead_of_its_ready_line() -> None:
    """The web viewer's URL on the server's stdout once read as "did not start within 120 s"."""
    from bcssn_sim.run.processes import serving

    with pytest.raises(RuntimeError, match="first line was not its ready line.*rerun web viewer"):
        with serving([sys.executable, "-c", "print('rerun web viewer: http://127.0.0.1:1/')"]):
            pass


def test_serve_with_a_viewer_that_cannot_start_says_so_and_exits(tmp_path: Path) -> None:
    env, _ = marked_env()
    env["RERUN_CLI_PATH"] = str(tmp_path / "no-such-rerun")
    serve = subprocess.run(
        cli_command("serve", "--planner", "constant-velocity", "--viewer", "web", "--record", str(tmp_path / "x.rrd")),
        capture_output=True,
        text=True,
        env=env,
        timeout=STARTUP_S,
    )
    assert serve.returncode == 2, serve.stderr[-2000:]
    assert "bcssn-sim serve: --viewer web: RERUN_CLI_PATH=" in serve.stderr and "Traceback" not in serve.stderr
