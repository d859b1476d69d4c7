"""``bcssn-sim report``: Table 1 rows and markdown from eval JSON, with the lane-keeping columns when given."""

import json

import pytest

from bcssn_sim.cli import main
from server.report import markdown, table_rows


def _eval_result(planner: str, front: int, miles: float) -> dict:
    per_mile = 1000.0 / miles
    return {"planner": planner, "episodes": 30, "miles": miles, "collisions": {"front": front, "side": 1, "rear": 0,
                                                                               "total": front + 1},
            "collisions_per_1000_miles": {"front": front * per_mile, "side": per_mile, "rear": 0.0,
                                          "total": (front + 1) * per_mile},
            "latency_ms": {"p50": 2.0, "p99": 3.0}, "ade_m": 0.5, "fde_m": 1.0}


def _probe(gain: float) -> dict:
    return {"planner": "x", "offset_gain": gain, "heading_gain_per_rad": 10 * gain, "bias_m": 0.01, "samples": 150}


def test_rows_keep_the_order_and_round_the_rates():
    rows = table_rows([_eval_result("expert", 0, 3.0), _eval_result("bcssn", 2, 2.0)])
    assert [r["planner"] for r in rows] == ["expert", "bcssn"]
    assert rows[1]["collisions_per_1000_miles"] == {"front": 1000.0, "side": 500.0, "rear": 0.0, "total": 1500.0}
    assert "lane keeping" not in markdown(rows)


def test_lane_keeping_columns_need_one_probe_per_result():
    results = [_eval_result("expert", 0, 3.0), _eval_result("bcssn", 2, 2.0)]
    rows = table_rows(results, [_probe(-0.65), _probe(-0.02)])
    text = markdown(rows)
    assert "lane keeping: y per m offset" in text and "| -0.65 | -6.5 |" in text and "| -0.02 | -0.2 |" in text
    with pytest.raises(ValueError, match="one per planner"):
        table_rows(results, [_probe(-0.65)])


def test_cli_writes_markdown_and_json(tmp_path):
    paths = []
    for name, front in (("expert", 0), ("bcssn", 3)):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(_eval_result(name, front, 2.5)))
    probe = tmp_path / "probe.json"
    probe.write_text(json.dumps(_probe(-0.5)))
    out = tmp_path / "results" / "table"
    assert main(["report", *map(str, paths), "--lane-keeping", str(probe), str(probe), "--out", str(out),
                 "--note", "Ours."]) == 0
    assert out.with_suffix(".md").read_text().rstrip().endswith("Ours.")
    assert [r["lane_keeping"]["offset_gain"] for r in json.loads(out.with_suffix(".json").read_text())] == [-0.5, -0.5]
