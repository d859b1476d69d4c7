"""serve's settings: BCSSN_* environment variables apply, a flag overrides them only when given, one default."""

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bcssn_sim import settings
from bcssn_sim.cli.demo import configure as configure_demo
from bcssn_sim.cli.serve import configure as configure_serve
from bridge.endpoints import free_endpoint
from model.planners.registry import DEFAULT_PLANNER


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
    serve, demo = argparse.ArgumentParser(), argparse.ArgumentParser()
    configure_serve(serve)
    configure_demo(demo)
    dest = settings.SERVER.dest("planner")
    assert not hasattr(serve.parse_args([]), dest) and not hasattr(demo.parse_args([]), dest), "left to the settings"
    assert settings.from_arguments(settings.SERVER, serve.parse_args([])).planner == DEFAULT_PLANNER
    assert settings.run_config(settings.DEMO, demo.parse_args([]), {}, {}).server.planner == DEFAULT_PLANNER


def test_a_variable_is_one_field_and_a_flag_beside_it_wins():
    parser = argparse.ArgumentParser()
    configure_demo(parser)
    environ = {"BCSSN_PLANNER_THREADS": "3", "BCSSN_RUN_SEED": "7", "BCSSN_PLANNER": "expert"}
    config = settings.run_config(settings.DEMO, parser.parse_args(["--seed", "9"]), environ, {})
    assert (config.runtime.threads, config.seed, config.server.planner) == (3, 9, "expert")


def test_every_setting_has_its_own_variable_and_flag():
    table = settings.environment_table(settings.SECTIONS)
    assert len({variable for variable, _, _ in table}) == len(table)
    for section in settings.SECTIONS:  # a flag is one command's (eval's --listen and serve's are two settings)
        flags = [section.flag(name) for name in section.fields()]
        assert len(set(flags)) == len(flags), section.model.__name__
    assert all(variable.startswith("BCSSN_") for variable, _, _ in table)


def test_a_bad_variable_names_itself():
    with pytest.raises(settings.SettingsError, match=r"--planner-threads \(BCSSN_PLANNER_THREADS\)"):
        settings.from_arguments(settings.PLANNER_RUNTIME, argparse.Namespace(), environ={"BCSSN_PLANNER_THREADS": "0"})


def test_the_configuration_page_lists_every_variable():
    page = (Path(__file__).resolve().parent.parent / "docs" / "configuration.md").read_text()
    missing = [
        variable for variable, _, _ in settings.environment_table(settings.SECTIONS) if f"`{variable}`" not in page
    ]
    assert not missing, f"docs/configuration.md lacks {missing}"
