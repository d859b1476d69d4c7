"""``bcssn-sim report``: Table 1 from EvalResult files, rates with intervals, overlapping rows marked,
lane-keeping columns when given."""

import json

import pytest

from bcssn_sim.cli import main
from model.evaluation.episodes import EpisodeMetrics
from model.evaluation.lane_keeping import LaneKeepingResponse
from model.evaluation.result import EvalResult, RunSettings
from model.evaluation.table import markdown, table
from unity_protocol.messages import CollisionType


def _result(planner: str, front: int, miles: float, episodes: int = 10) -> EvalResult:
    """``episodes`` episodes over ``miles``, the first with ``front`` front collisions and one side one."""
    outcomes = [
        EpisodeMetrics(
            scenario="plain",
            seed=i,
            episode_id=i,
            steps=100,
            miles=miles / episodes,
            collisions={
                CollisionType.FRONT: front if i == 0 else 0,
                CollisionType.SIDE: int(i == 0),
                CollisionType.REAR: 0,
            },
            step_latency_ms=[2.0],
        )
        for i in range(episodes)
    ]
    return EvalResult.build(planner, RunSettings(scenario="all", seed=0, episodes_requested=episodes), outcomes)


def _probe(gain: float) -> LaneKeepingResponse:
    return LaneKeepingResponse(
        planner="x",
        episodes=10,
        seed=0,
        offset_gain=gain,
        heading_gain_per_rad=10 * gain,
        bias_m=0.01,
        residual_rms_m=0.0,
        samples=150,
    )


def test_rows_keep_the_order_show_intervals_and_mark_overlaps():
    data = table([_result("expert", 0, 300.0), _result("bcssn", 2, 2.0), _result("constant-velocity", 99, 3.0)])
    assert [r.name for r in data.rows] == ["expert", "bcssn", "constant-velocity"]
    assert data.rows[1].collisions_per_1000_miles.front.per_1000_miles == pytest.approx(1000.0)
    assert data.rows[0].total_overlaps_with == []  # 1 in 300 miles against 3 in 2 and 100 in 3
    assert data.rows[1].total_overlaps_with == [] and data.rows[2].total_overlaps_with == []
    close = table([_result("a", 2, 3.0), _result("b", 0, 3.0)])
    assert close.rows[0].total_overlaps_with == ["b"] and close.rows[1].total_overlaps_with == ["a"]
    text = markdown(close)
    assert "| a | 667 [" in text and "total CI overlaps" in text and "| b |" in text
    assert "lane keeping" not in text


def test_a_row_with_braked_steps_says_it_is_not_the_planners_alone():
    clean = _result("clean", 0, 3.0)
    braked = _result("braked", 0, 3.0)
    braked = EvalResult.build(
        "braked", braked.run, [EpisodeMetrics(**{**e.model_dump(), "braked_steps": 3}) for e in braked.episodes]
    )
    assert braked.braked_steps == 30 and clean.braked_steps == 0
    text = markdown(table([clean, braked]))
    assert "| clean |" in text and "| braked (NOT the planner's alone: 30 braked steps) |" in text
    stopped = _result("stopped", 0, 3.0).model_copy(update={"complete": False})
    assert "| stopped (incomplete run) |" in markdown(table([clean, stopped]))


def test_displacement_over_part_of_a_run_says_how_many_steps_it_covers():
    """Found on the way: a run resumed after a stopped part compares plans only in the parts that ended on their
    own, and Table 1 showed ResNet-50's ADE of its last 4,790 steps as if it were of all 82,600."""
    from model.evaluation.displacement import DisplacementSummary

    def compared(name: str, steps: int) -> EvalResult:
        summary = DisplacementSummary(reference_planner="expert", ade_m=1.5, fde_m=3.0, steps_compared=steps)
        return _result(name, 0, 3.0).model_copy(update={"displacement": summary})

    text = markdown(table([compared("whole", 1003), compared("part", 250)]))  # 1000 steps each
    assert "| 1.50 | 3.00 |" in _row(text, "whole")
    assert "| 1.50 (250 of 1,000 steps) | 3.00 |" in _row(text, "part")


def test_rows_of_a_safety_layer_show_the_plans_it_replaced_with_their_interval():
    bare = _result("bcssn", 0, 10.0)
    layered = EvalResult.build(
        "bcssn+safety", bare.run, [EpisodeMetrics(**{**e.model_dump(), "interventions": 4}) for e in bare.episodes]
    )
    assert "plans replaced" not in markdown(table([bare, _result("expert", 0, 10.0)]))
    text = markdown(table([bare, layered]))
    assert "plans replaced /1000 mi [95% CI]" in text
    assert "| 40 = 4000 [" in text  # 40 plans in 10 miles
    assert _row(text, "bcssn").endswith("| - |")  # no layer: not "0 replaced"


def test_a_layer_that_replaced_nothing_is_told_from_no_layer():
    """The server says whether a layer ran; a file from before it said counts a layer where one replaced a plan."""
    said = {name: _result(name, 0, 10.0).model_copy(update={"safety_layer": ran}) for name, ran in _LAYERS.items()}
    text = markdown(table(list(said.values())))
    assert _row(text, "idle-layer").endswith("| 0 = 0 [0, 369] |")  # 0 in 10 miles: bounded by the interval
    assert _row(text, "no-layer").endswith("| - |") and _row(text, "unsaid").endswith("| - |")
    scenarios = markdown(table(list(said.values()), by_scenario=True)).split("\n\n")[1]
    assert _row(scenarios, "idle-layer").endswith("| 0 = 0 [0, 369] |")
    assert _row(scenarios, "no-layer").endswith("| - |")
    assert said["unsaid"].layer_replacements() is None and said["idle-layer"].layer_replacements() is not None


_LAYERS = {"idle-layer": True, "no-layer": False, "unsaid": None}


def _row(text: str, start: str) -> str:
    (line,) = [line for line in text.splitlines() if line.startswith(f"| {start} |")]
    return line


def test_published_figures_stand_in_a_column_of_their_own_and_must_name_a_row():
    rows = [_result("bcssn", 2, 2.0), _result("expert", 0, 3.0)]
    assert "paper, on l5kit" not in markdown(table(rows))
    text = markdown(table(rows, paper={"bcssn": "3.7"}))
    (bcssn_line,) = [line for line in text.splitlines() if line.startswith("| bcssn |")]
    assert "paper, on l5kit (not ours): total /1000 mi" in text and bcssn_line.endswith("| 3.7 |")
    assert [line for line in text.splitlines() if line.startswith("| expert |")][0].endswith("| - |")
    with pytest.raises(ValueError, match="not in the table: \\['BCSSN'\\]"):
        table(rows, paper={"BCSSN": "3.7"})


def test_by_scenario_each_results_episodes_are_split_where_they_happened():
    result = _result("bcssn", 2, 10.0)  # episode 0 (plain) has the collisions: make half the episodes cut_in
    result = EvalResult.build(
        "bcssn",
        result.run,
        [
            EpisodeMetrics(**{**e.model_dump(), "scenario": "cut_in" if e.episode_id % 2 else "plain"})
            for e in result.episodes
        ],
    )
    data = table([result], by_scenario=True)
    assert [(r.scenario, r.episodes) for r in data.by_scenario] == [("plain", 5), ("cut_in", 5)]
    assert data.by_scenario[0].collisions_per_1000_miles.total.count == 3
    assert data.by_scenario[1].collisions_per_1000_miles.total.count == 0
    text = markdown(data)
    assert "| bcssn | plain | 5 | 5.00 | 2/1/0 | 600 [" in text
    assert "| bcssn | cut_in | 5 | 5.00 | 0/0/0 | 0 [0, " in text
    assert "| scenario |" not in markdown(table([result]))


def test_lane_keeping_columns_need_one_probe_per_result():
    results = [_result("expert", 0, 3.0), _result("bcssn", 2, 2.0)]
    text = markdown(table(results, [_probe(-0.65), _probe(-0.02)]))
    assert "lane keeping: y per m offset" in text and "| -0.65 | -6.5 |" in text and "| -0.02 | -0.2 |" in text
    with pytest.raises(ValueError, match="one per planner"):
        table(results, [_probe(-0.65)])
    with pytest.raises(ValueError, match="labels"):
        table([results[0], results[0]])


def test_cli_writes_markdown_and_json_and_refuses_what_is_not_a_result(tmp_path, capsys):
    paths = []
    for name, front in (("expert", 0), ("bcssn", 3)):
        paths.append(tmp_path / f"{name}.json")
        _result(name, front, 2.5).write(paths[-1])
    probe = tmp_path / "probe.json"
    _probe(-0.5).write(probe)
    out = tmp_path / "results" / "table"
    assert (
        main(
            ["report", *map(str, paths), "--lane-keeping", str(probe), str(probe), "--out", str(out), "--note", "Ours."]
        )
        == 0
    )
    assert out.with_suffix(".md").read_text().rstrip().endswith("Ours.")
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [r["lane_keeping"]["offset_gain"] for r in rows] == [-0.5, -0.5]
    assert rows[1]["collisions_per_1000_miles"]["total"]["count"] == 4
    broken = tmp_path / "old.json"
    broken.write_text(json.dumps({"planner": "expert", "episodes": 3}))
    assert main(["report", str(broken), "--out", str(out)]) == 2
    assert "old.json is not a bcssn-sim eval result" in capsys.readouterr().err
