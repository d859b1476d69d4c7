"""The README's test command (`make test`, which CI runs through .ci/run) lints, checks the format and the
types before it runs pytest, so a lint or type error fails the build."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def make_n(target: str) -> subprocess.CompletedProcess[str]:
    """`make -n TARGET` as a user would type it: without the MAKEFLAGS (and ARGS) of a make this test runs under."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES")}
    return subprocess.run(
        ["make", "-n", target, "ARGS="], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60, env=env
    )


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_test_runs_ruff_format_check_and_mypy_before_pytest():
    done = make_n("test")
    assert done.returncode == 0, done.stderr
    commands = [line.strip() for line in done.stdout.splitlines()]
    order = [
        next(i for i, c in enumerate(commands) if c.endswith(tool))
        for tool in ("ruff check .", "ruff format --check .", "mypy", "-m pytest")
    ]
    assert order == sorted(order), commands


def test_ci_runs_make_test():
    assert (REPO_ROOT / ".ci" / "run").read_text().strip().splitlines()[-1] == "make test"


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_test_fast_lints_and_deselects_the_slow_tiers_without_apt():
    done = make_n("test-fast")
    assert done.returncode == 0, done.stderr
    assert "apt-get" not in done.stdout and "dpkg" not in done.stdout, done.stdout
    commands = [line.strip() for line in done.stdout.splitlines()]
    assert any(c.endswith("mypy") for c in commands), commands
    pytest_command = next(c for c in commands if "-m pytest" in c)
    assert '-m "not slow and not csharp and not browser and not l5kit"' in pytest_command


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_test_runs_every_test_with_the_toolchains():
    done = make_n("test")
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("dpkg -s") == 2, done.stdout  # the C# and browser toolchains' checks
    pytest_command = next(line.strip() for line in done.stdout.splitlines() if "-m pytest" in line)
    assert ' -m "' not in pytest_command, pytest_command


def test_the_fast_tiers_markers_are_registered():
    import tomllib

    options = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--strict-markers" in options["addopts"]
    assert {m.split(":")[0] for m in options["markers"]} >= {"slow", "csharp", "browser", "l5kit"}
