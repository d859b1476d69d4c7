"""Scenario files (issue 27): the built-ins are files that validate and draw what the Python scenarios drew, the
committed JSON Schema is the models', bad files are refused naming file, field and line (exit 2), an episode is a
pure function of (file, seed) drawn in the documented order, suites weigh their scenarios, installed packages'
files are found through the entry-point group, and a file written from the schema alone runs in ``eval``."""

import dataclasses
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
import yaml

from bcssn_sim.cli import main
from bcssn_sim.run.config import RunConfig
from world.scenario_format import SCHEMA_PATH, schema_text
from world.scenario_loading import ScenarioFileError, installed_scenario_files, load_scenario
from world.scenario_sampling import sample
from world.scenarios import BUILTIN_DIR, SCENARIOS, make_scenario, run_catalogue

BUILTIN_FILES = sorted(p for p in BUILTIN_DIR.glob("*.yaml") if p.name != "suite.yaml")

# Written from the schema alone: a slow car ahead in the ego's lane and a stream of cars in the other lane.
SLOW_LEAD = """
version: 1
name: slow_lead
duration_s: 12
ego:
  column: E1
  start_s_m: 120
  speed_mps: {uniform: [9, 11]}
agents:
  - kind: vehicle
    column: E1
    start_s_m: ego_start_s_m + 40
    speed_mps: {normal: [5, 0.5]}
    driver: {desired_speed_mps: 5, time_headway_s: 1.5}
  - kind: stream
    column: E2
    from_s_m: 60
    to_s_m: 300
    gap_m: [25, 45]
    speed_mps: {choice: [10, 12]}
environment: {road_grade_rad: 0.01}
"""


def write(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_built_in_files_validate(capsys):
    assert [p.stem for p in BUILTIN_FILES] == sorted(SCENARIOS)
    assert main(["scenario", "validate", *map(str, BUILTIN_FILES), str(BUILTIN_DIR / "suite.yaml")]) == 0
    out = capsys.readouterr().out
    assert out.count(": ok (") == len(BUILTIN_FILES) + 1
    assert "suite.yaml: ok (suite of plain, lead_brake, cut_in, crossing, fast_follower)" in out


def test_the_committed_schema_is_the_generated_one_and_admits_the_built_ins():
    assert SCHEMA_PATH.read_text() == schema_text(), "run `bcssn-sim scenario schema --out` and commit"
    schema = json.loads(SCHEMA_PATH.read_text())
    for path in BUILTIN_FILES:
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"version": 1, "name": "x", "duration_s": [1], "ego": {}}, schema)


def _spec_digest(seeds: int) -> str:
    """Every float of every built-in's Scenario (ego, agents' specs, paths, environment), bit for bit."""
    digest = hashlib.sha256()
    for name in SCENARIOS:
        for seed in range(seeds):
            s = make_scenario(name, seed)
            rows: list = [s.name, s.seed, float(s.duration_s).hex(), s.route, float(s.ego_s0_m).hex()]
            rows += [float(s.ego_speed0_mps).hex(), s.environment.model_dump_json()]
            rows.append(hashlib.sha256(s.ego_path.points.tobytes()).hexdigest())
            for a in s.agents:
                rows.append(
                    [
                        a.track_id,
                        hashlib.sha256(a.path.points.tobytes()).hexdigest(),
                        *(float(v).hex() for v in (a.s0_m, a.speed0_mps, a.length_m, a.width_m)),
                        [float(v).hex() for v in dataclasses.astuple(a.driver)],
                        a.label,
                        None if a.hard_brake is None else [float(v).hex() for v in dataclasses.astuple(a.hard_brake)],
                        None if a.lane_change is None else [float(v).hex() for v in dataclasses.astuple(a.lane_change)],
                    ]
                )
            digest.update(json.dumps(rows).encode())
    return digest.hexdigest()


def test_the_built_ins_draw_exactly_what_the_python_scenarios_drew():
    # The Python functions' digest (the tree before the files, same computation): any change of draw order or of
    # an operation moves some float of some seed.
    assert _spec_digest(40) == "6aa2e3d2ace269704d6551fdc95766d28b1a3e0f7a29cb016994594e32a35b88"


def show(capsys, path: Path | str, seed: int) -> str:
    assert main(["scenario", "show", str(path), "--seed", str(seed)]) == 0
    return capsys.readouterr().out


def test_show_is_a_pure_function_of_file_and_seed(tmp_path, capsys):
    path = write(tmp_path, SLOW_LEAD)
    first = show(capsys, path, 3)
    assert show(capsys, path, 4) != first
    assert show(capsys, path, 3) == first
    episode = json.loads(first)
    assert episode["name"] == "slow_lead" and episode["seed"] == 3 and episode["route"] == ["E1_in", "E1_x", "E1_out"]
    lead, *stream = episode["agents"]
    assert lead["s0_m"] == 160.0 and lead["driver"]["desired_speed_mps"] == 5.0 and stream
    assert all(car["column"] == "E2" and car["speed0_mps"] in (10.0, 12.0) for car in stream)


def test_draws_follow_the_documented_order(tmp_path):
    """Variables in file order, the ego, then a vehicle's own variables, speed, driver (4 default draws),
    length, width, start, then the environment: the same numbers as drawing them by hand."""
    path = write(
        tmp_path,
        """
version: 1
name: order
duration_s: 5
variables: {a: {uniform: [0, 1]}, b: {normal: [10, 2]}, c: a + b}
ego: {column: E2, start_s_m: 100, speed_mps: {uniform: [5, 6]}}
agents:
  - kind: vehicle
    variables: {d: {choice: [1, 2, 3]}}
    column: E2
    start_s_m: ego_start_s_m + 20 * d
    speed_mps: c
    length_m: {uniform: [4, 5]}
environment: {wind_speed_mps: {uniform: [0, 1]}}
""",
    )
    episode = sample(load_scenario(path), 11)
    rng = np.random.default_rng(11)
    a, b = rng.uniform(0, 1), rng.normal(10, 2)
    ego_speed, d = rng.uniform(5, 6), [1, 2, 3][int(rng.integers(3))]
    driver = [rng.uniform(1.0, 2.0), rng.uniform(1.5, 2.5), rng.uniform(1.2, 2.0), rng.uniform(2.0, 3.0)]
    length, wind = rng.uniform(4, 5), rng.uniform(0, 1)
    (car,) = episode.agents
    assert episode.ego_speed0_mps == ego_speed and car.speed0_mps == a + b and car.s0_m == 100 + 20 * d
    assert [car.driver.max_accel_mps2, car.driver.comfort_decel_mps2, car.driver.time_headway_s] == driver[:3]
    assert car.driver.min_gap_m == driver[3] and car.length_m == length and car.width_m == 1.9
    assert episode.environment.wind_x_mps == wind * np.cos(0.0)


MINIMAL = (
    "version: 1\nname: bad\nduration_s: {duration}\nego:\n  column: {column}\n  start_s_m: 100\n  speed_mps: {speed}\n"
)


@pytest.mark.parametrize(
    ("values", "loc", "message", "line"),
    [
        ({"duration": "[1, 2]"}, "duration_s", "expected a number, an expression", 3),
        ({"column": "E9"}, "ego.column", "unknown column 'E9'", 5),
        ({"duration": "-3"}, "duration_s", "must be positive, got -3", 3),
        ({"duration": "0"}, "duration_s", "must be positive, got 0", 3),
        ({"speed": "speedd * 2"}, "ego.speed_mps", "'speedd * 2' names 'speedd', which is not defined", 7),
        ({"speed": "__import__('os').getcwd()"}, "ego.speed_mps", "a call is one of min, max", 7),
        ({"speed": "ego_width_m.real"}, "ego.speed_mps", "Attribute is not allowed in an expression", 7),
        ({"speed": "2 ** 3"}, "ego.speed_mps", "operator Pow is not one of + - * /", 7),
        ({"speed": "true"}, "ego.speed_mps", "expected a number, an expression", 7),
    ],
)
def test_validate_refuses_a_bad_file_naming_field_and_line(tmp_path, capsys, values, loc, message, line):
    text = MINIMAL.format(**{"duration": "10", "column": "E2", "speed": "10", **values})
    path = write(tmp_path, text)
    with pytest.raises(ScenarioFileError) as caught:
        load_scenario(path)
    (problem,) = caught.value.problems
    assert (".".join(map(str, problem.loc)), problem.line) == (loc, line) and message in problem.message
    assert main(["scenario", "validate", str(BUILTIN_FILES[0]), str(path)]) == 2
    assert f"{path}:{line}: {loc}: " in capsys.readouterr().err


@pytest.mark.parametrize(
    ("agent", "loc", "message"),
    [
        (
            "{kind: stream, column: X1, from_s_m: 0, to_s_m: 100, gap_m: [10, 20], speed_mps: 5}",
            "agents.0.column",
            "unknown column 'X1'",
        ),
        (
            "{kind: stream, column: E1, from_s_m: 300, to_s_m: 100, gap_m: [10, 20], speed_mps: 5}",
            "agents.0.to_s_m",
            "range is empty",
        ),
        (
            "{kind: stream, column: E1, from_s_m: 0, to_s_m: 100, gap_m: [0, 20], speed_mps: 5}",
            "agents.0.gap_m",
            "need 0 < min <= max",
        ),
        ("{kind: vehicle, column: E1, start_s_m: nope, speed_mps: 5}", "agents.0.start_s_m", "names 'nope'"),
        ("{kind: vehicle, column: E1, speed_mps: 5}", "agents.0", "exactly one of start_s_m and meet_ego"),
        ("{kind: vehicle, column: E1, start_s_m: 1, speed_mps: 5, colour: red}", "agents.0.colour", "Extra inputs"),
        ("{kind: truck, column: E1}", "agents.0", "does not match any of the expected tags"),
        ("{kind: vehicle, column: E1, meet_ego: {}, speed_mps: 5}", "agents.0.meet_ego", "needs a side-road column"),
        ("{kind: vehicle, column: E1, start_s_m: 1, speed_mps: 5, length_m: -4}", "agents.0.length_m", "positive"),
        ("{kind: vehicle, column: E1, start_s_m: 1, speed_mps: -1}", "agents.0.speed_mps", "at least 0, got -1"),
        (
            "{kind: vehicle, column: E1, start_s_m: 1, speed_mps: 5, driver: {comfort_decel_mps2: 0}}",
            "agents.0.driver.comfort_decel_mps2",
            "must be positive, got 0",
        ),
        (
            "{kind: vehicle, column: E1, start_s_m: 1, speed_mps: 5, lane_change: "
            "{offset_m: 3, duration_s: 0, trigger_ahead_m: 0}}",
            "agents.0.lane_change.duration_s",
            "must be positive, got 0",
        ),
    ],
)
def test_validate_refuses_bad_agents(tmp_path, agent, loc, message):
    text = MINIMAL.format(duration=10, column="E2", speed=10) + f"agents:\n  - {agent}\n"
    with pytest.raises(ScenarioFileError) as caught:
        load_scenario(write(tmp_path, text))
    (problem,) = caught.value.problems
    assert ".".join(map(str, problem.loc)) == loc and message in problem.message and problem.line == 9


def test_a_variable_may_read_only_those_before_it(tmp_path):
    text = MINIMAL.format(duration=10, column="E2", speed="a") + "variables:\n  a: b + 1\n  b: 2\n"
    with pytest.raises(ScenarioFileError, match=r"variables\.a: 'b \+ 1' names 'b'"):
        load_scenario(write(tmp_path, text))


def test_the_documented_example_is_a_valid_file(tmp_path):
    page = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    example = page.split("```yaml\n", 1)[1].split("```", 1)[0]
    assert load_scenario(write(tmp_path, example)).name == "slow_lead"


def test_a_json_file_is_read_too(tmp_path, capsys):
    data = yaml.safe_load(SLOW_LEAD)
    path = write(tmp_path, json.dumps(data, indent=1), "slow_lead.json")
    assert show(capsys, path, 2) == show(capsys, write(tmp_path, SLOW_LEAD), 2)
    data["ego"]["column"] = "Q"
    path.write_text(json.dumps(data, indent=1))
    with pytest.raises(ScenarioFileError, match=r"slow_lead\.json:\d+: ego\.column: unknown column 'Q'"):
        load_scenario(path)


def test_a_suite_weighs_files_and_names(tmp_path):
    write(tmp_path, SLOW_LEAD, "slow_lead.yaml")
    suite = write(
        tmp_path, "version: 1\nscenarios:\n  - file: slow_lead.yaml\n  - name: cut_in\n    weight: 2\n", "s.yaml"
    )
    catalogue = run_catalogue((), suite)
    assert catalogue.suite == ("slow_lead", "cut_in", "cut_in")
    assert [catalogue.episode_spec("all", 5, i) for i in range(4)] == [
        ("slow_lead", 5),
        ("cut_in", 6),
        ("cut_in", 7),
        ("slow_lead", 8),
    ]
    assert catalogue.episode_spec("plain", 0, 3) == ("plain", 3)  # the built-ins stay known by name
    assert catalogue.make("slow_lead", 1).agents[0].path is catalogue.make("slow_lead", 2).agents[0].path
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        catalogue.episode_spec("nope", 0, 0)


def test_validate_refuses_a_suite_naming_an_unknown_scenario(tmp_path, capsys):
    suite = write(tmp_path, "version: 1\nscenarios:\n  - name: nope\n", "s.yaml")
    assert main(["scenario", "validate", str(suite)]) == 2
    assert f"{suite}: unknown scenario 'nope'" in capsys.readouterr().err


def test_a_run_with_scenario_files_refuses_resume_replay_and_from_log(tmp_path):
    path = write(tmp_path, SLOW_LEAD)
    for other in ("resume", "replay", "from_log"):
        with pytest.raises(ValueError, match="--scenario-file and --suite run scenario files"):
            RunConfig(scenario_file=[path], **{other: path})
    assert RunConfig(scenario_file=[path], suite=path).scenario_file == [path]


def test_a_file_may_not_take_a_built_in_name(tmp_path):
    with pytest.raises(ValueError, match="scenario 'plain' of .* is also built-in's"):
        run_catalogue([write(tmp_path, SLOW_LEAD.replace("slow_lead", "plain"))])


def test_render_pictures_the_start(tmp_path):
    out = tmp_path / "start.png"
    assert main(["scenario", "render", "crossing", "--seed", "1", "--out", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image is not None and image.shape[2] == 3
    ego_green = np.all(image == (60, 200, 60), axis=-1)  # world.scenario_render.EGO_BGR
    agent_blue = np.all(image == (220, 120, 40), axis=-1)
    assert ego_green.sum() > 20 and agent_blue.sum() > 20 * 2


def _plugin(root: Path) -> Path:
    """A real distribution on a path of its own: a module, its scenario directory, its dist-info with the entry
    point (what `pip install` of a package declaring it would leave)."""
    package = root / "town_extras"
    (package / "scenarios").mkdir(parents=True)
    (package / "__init__.py").write_text(
        "from pathlib import Path\n\ndef scenario_files():\n    return [Path(__file__).parent / 'scenarios']\n"
    )
    (package / "scenarios" / "slow_lead.yaml").write_text(SLOW_LEAD)
    info = root / "town_extras-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: town-extras\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[bcssn_sim.scenarios]\nextras = town_extras:scenario_files\n")
    return root


def test_an_installed_package_ships_scenarios_through_the_entry_point(tmp_path, monkeypatch):
    root = _plugin(tmp_path)
    monkeypatch.syspath_prepend(str(root))
    found = [item for item in installed_scenario_files() if item.source.endswith("of town-extras")]
    assert [(item.source, item.path) for item in found] == [
        ("entry point extras of town-extras", root / "town_extras" / "scenarios" / "slow_lead.yaml")
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    listing = subprocess.run(
        [sys.executable, "-m", "bcssn_sim.cli", "scenarios"], capture_output=True, text=True, env=env, timeout=120
    )
    assert listing.returncode == 0, listing.stderr
    assert re.search(r"^slow_lead +entry point extras of town-extras \(.*slow_lead\.yaml\)$", listing.stdout, re.M)
    assert re.search(r"^plain +built-in \(.*plain\.yaml\)$", listing.stdout, re.M)
    shown = subprocess.run(
        [sys.executable, "-m", "bcssn_sim.cli", "scenario", "show", "slow_lead", "--seed", "0"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert shown.returncode == 0 and json.loads(shown.stdout)["name"] == "slow_lead", shown.stderr


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["expert", "constant-velocity"])
def test_a_file_written_from_the_schema_runs_in_eval(tmp_path, planner):
    path = write(tmp_path, SLOW_LEAD)
    result_path = tmp_path / "result.json"
    done = subprocess.run(
        [sys.executable, "-m", "bcssn_sim.cli", "eval", "--planner", planner, "--scenario-file", str(path)]
        + ["--episodes", "2", "--worlds", "2", "--world-processes", "1", "--no-record", "--json", str(result_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(result_path.read_text())
    assert [(e["scenario"], e["seed"]) for e in result["episodes"]] == [("slow_lead", 0), ("slow_lead", 1)]
    front = sum(e["collisions"].get("front", 0) for e in result["episodes"])
    # the expert keeps behind the slow car; constant velocity drives into it: the file's agents are in the world
    assert front == (0 if planner == "expert" else 2)


@pytest.mark.parametrize("command", ["eval", "world"])
def test_a_run_with_an_invalid_file_stops_before_it_starts(tmp_path, command):
    bad = write(tmp_path, SLOW_LEAD.replace("column: E2", "column: E7"))
    done = subprocess.run(
        [sys.executable, "-m", "bcssn_sim.cli", command, "--scenario-file", str(bad), "--episodes", "1"]
        + (["--planner", "expert", "--no-record"] if command == "eval" else ["--retry-deadline", "1"]),
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert done.returncode == 2, done.stderr
    assert f"{bad}:16: agents.1.column: unknown column 'E7'" in done.stderr


@pytest.mark.parametrize(
    ("speed", "message"),
    [
        ("1 / (ego_width_m - ego_width_m)", "float division by zero"),
        ("10" + "0" * 400, "int too large to convert to float"),
        ("1e400", "a number must be finite"),
        ("sqrt(-1)", "a number must be finite"),
        ("min(1)", "not iterable"),
        ("1" + " + 1" * 300, "at most 500 characters"),
    ],
)
def test_numbers_no_episode_can_have_are_refused(tmp_path, speed, message):
    with pytest.raises(ScenarioFileError, match=re.escape(message)):
        load_scenario(write(tmp_path, MINIMAL.format(duration=10, column="E2", speed=speed)))


def test_a_stream_is_bounded_by_what_an_observation_holds(tmp_path):
    stream = "{kind: stream, column: E1, from_s_m: 0, to_s_m: 1e9, gap_m: [0.01, 0.02], speed_mps: 5}"
    text = MINIMAL.format(duration=10, column="E2", speed=10) + f"agents:\n  - {stream}\n"
    with pytest.raises(ScenarioFileError, match="agents.0: the stream has more than the 512 agents"):
        load_scenario(write(tmp_path, text))


def test_the_environment_stays_within_the_wire_bounds(tmp_path):
    text = MINIMAL.format(duration=10, column="E2", speed=10) + "environment: {road_grade_rad: 0.9}\n"
    with pytest.raises(ScenarioFileError, match=r":\d+: environment: road_grade_rad: Input should be less than"):
        load_scenario(write(tmp_path, text))


@pytest.mark.slow
def test_a_suite_runs_in_eval_with_its_weights(tmp_path):
    write(tmp_path, SLOW_LEAD, "slow_lead.yaml")
    suite = write(
        tmp_path, "version: 1\nscenarios:\n  - {file: slow_lead.yaml, weight: 2}\n  - {name: cut_in}\n", "s.yaml"
    )
    result_path = tmp_path / "result.json"
    done = subprocess.run(
        [sys.executable, "-m", "bcssn_sim.cli", "eval", "--planner", "constant-velocity", "--suite", str(suite)]
        + ["--episodes", "3", "--worlds", "2", "--world-processes", "1", "--no-record", "--json", str(result_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    episodes = json.loads(result_path.read_text())["episodes"]
    assert [(e["scenario"], e["seed"]) for e in episodes] == [("slow_lead", 0), ("slow_lead", 1), ("cut_in", 2)]
