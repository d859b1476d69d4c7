"""serve's settings: BCSSN_* environment variables apply, a flag overrides them only when given, one default."""

import os
import subprocess
import sys

from bcssn_sim.cli.demo import configure as configure_demo
from bcssn_sim.cli.serve import configure as configure_serve
from bridge.endpoints import free_endpoint
from model.planners.registry import DEFAULT_PLANNER
from server.settings import ServerSettings


def ready_line(env: dict[str, str], *flags: str) -> str:
    process = subprocess.Popen(
        [sys.executable, "-m", "bcssn_sim.cli", "serve", "--listen", free_endpoint(), "--log-level", "WARNING", *flags],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, **env},
    )
    try:
        return process.stdout.readline()
    finally:
        process.terminate()
        process.wait(30)


def test_environment_variables_apply_when_no_flag_is_given():
    line = ready_line({"BCSSN_PLANNER": "constant-velocity", "BCSSN_RECORDING": "false"})
    assert "planner=constant-velocity" in line and "recording=" not in line, line


def test_a_given_flag_overrides_the_environment():
    line = ready_line(
        {"BCSSN_PLANNER": "constant-velocity", "BCSSN_SAFETY": "true"}, "--planner", "expert", "--no-record"
    )
    assert "planner=expert+safety" in line, line


def test_the_record_path_is_read(tmp_path):
    path = tmp_path / "session.rrd"
    line = ready_line({"BCSSN_PLANNER": "constant-velocity", "BCSSN_RECORD": str(path)})
    assert f"recording={path}" in line, line


def test_one_default_planner():
    import argparse

    serve, demo = argparse.ArgumentParser(), argparse.ArgumentParser()
    configure_serve(serve)
    configure_demo(demo)
    assert serve.parse_args([]).planner is None, "serve leaves the planner to its settings"
    assert demo.parse_args([]).planner == DEFAULT_PLANNER == ServerSettings().planner
