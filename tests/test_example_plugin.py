"""examples/my_planner as a user would ship it: its own distribution, installed into this environment,
found through the ``bcssn_sim.planners`` entry point, listed by ``bcssn-sim planners`` and driven by
``bcssn-sim eval`` for an episode; uninstalled afterwards."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from model.planners.registry import find_planner, make_planner

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_planner"


def pip(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", *args], check=True)


def bcssn_sim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bcssn_sim.cli", *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> None:
    source = tmp_path_factory.mktemp("example") / "my_planner"
    shutil.copytree(EXAMPLE, source)  # builds in a copy: no build/ or egg-info in the repository
    pip("install", "--no-deps", "--no-build-isolation", str(source))
    try:
        yield
    finally:
        pip("uninstall", "-y", "my-planner")


def test_the_installed_example_is_found_through_its_entry_point(installed):
    entry = find_planner("my-planner")
    assert entry.origin == "plug-in my-planner 0.1.0 (my_planner.planner:LaneKeepingBrakePlanner)"
    planner = make_planner("my-planner")
    assert planner.name == "my-planner" and planner.needs_raster is False


@pytest.mark.slow
def test_planners_lists_it_and_eval_drives_an_episode_with_it(installed, tmp_path: Path):
    listing = bcssn_sim("planners", "--json", str(tmp_path / "planners.json"))
    assert listing.returncode == 0, listing.stderr
    rows = {row["name"]: row for row in json.loads((tmp_path / "planners.json").read_text())}
    assert rows["my-planner"]["needs_raster"] is False and rows["my-planner"]["origin"].startswith("plug-in my-planner")
    result = bcssn_sim(
        "eval",
        "--planner",
        "my-planner",
        "--episodes",
        "1",
        "--scenario",
        "lead_brake",
        "--no-record",
        "--json",
        str(tmp_path / "eval.json"),
    )
    assert result.returncode == 0, result.stderr[-2000:]
    metrics = json.loads((tmp_path / "eval.json").read_text())
    assert metrics["planner"] == "my-planner" and len(metrics["episodes"]) == 1 and metrics["steps"] > 100
    assert metrics["collisions_per_1000_miles"]["front"]["count"] == 0  # its rule stops behind the braking leader
