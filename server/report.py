"""``bcssn-sim report``: the paper's Table 1 (collisions per 1000 miles, front / side / rear / total)
from eval JSON files, as markdown and JSON; optionally with each planner's lane-keeping gains
(``bcssn-sim lane-keeping --json``), which explain much of what a learned planner hits."""

import argparse
import json
from pathlib import Path

COLUMNS = ("front", "side", "rear", "total")


def table_rows(results: list[dict], lane_keeping: list[dict] | None = None) -> list[dict]:
    """One row per eval result, in the given order; ``lane_keeping``: one probe result per eval result."""
    if lane_keeping is not None and len(lane_keeping) != len(results):
        raise ValueError(f"{len(lane_keeping)} lane-keeping files for {len(results)} eval results: give one per planner")
    rows = [{
        "planner": r.get("label", r["planner"]),
        "episodes": r["episodes"],
        "miles": round(r["miles"], 3),
        "collisions": r["collisions"],
        "collisions_per_1000_miles": {k: round(r["collisions_per_1000_miles"][k], 1) for k in COLUMNS},
        "ade_m": round(r["ade_m"], 3) if "ade_m" in r else None,
        "fde_m": round(r["fde_m"], 3) if "fde_m" in r else None,
        "latency_ms_p50": round(r["latency_ms"]["p50"], 2),
    } for r in results]
    for row, probe in zip(rows, lane_keeping or []):
        row["lane_keeping"] = {k: round(probe[k], 3) for k in ("offset_gain", "heading_gain_per_rad", "bias_m")}
    return rows


def markdown(rows: list[dict]) -> str:
    probed = any("lane_keeping" in row for row in rows)
    header = ("| planner | front | side | rear | total | collisions (f/s/r) | miles | episodes | ADE m | FDE m | "
              "step p50 ms |" + (" lane keeping: y per m offset | y per rad heading |" if probed else "")
              + "\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|---:|" if probed else "") + "\n")
    lines = []
    for row in rows:
        rate, count = row["collisions_per_1000_miles"], row["collisions"]
        line = (f"| {row['planner']} | " + " | ".join(f"{rate[k]:.1f}" for k in COLUMNS)
                + f" | {count['front']}/{count['side']}/{count['rear']} | {row['miles']:.2f} | {row['episodes']} | "
                + f"{_optional(row['ade_m'])} | {_optional(row['fde_m'])} | {row['latency_ms_p50']:.1f} |")
        if probed:
            probe = row.get("lane_keeping")
            line += " - | - |" if probe is None else f" {probe['offset_gain']:+.2f} | {probe['heading_gain_per_rad']:+.1f} |"
        lines.append(line)
    return header + "\n".join(lines) + "\n"


def _optional(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", nargs="+", type=Path, help="eval JSON files (bcssn-sim eval --json), in table order")
    parser.add_argument("--out", type=Path, required=True, help="writes OUT.md and OUT.json")
    parser.add_argument("--lane-keeping", nargs="+", type=Path, default=None, metavar="PROBE",
                        help="bcssn-sim lane-keeping --json files, one per result, in the same order")
    parser.add_argument("--note", default="", help="text printed under the table in the markdown")
    parser.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    probes = None if args.lane_keeping is None else [json.loads(path.read_text()) for path in args.lane_keeping]
    rows = table_rows([json.loads(path.read_text()) for path in args.results], probes)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(rows) + (f"\n{args.note}\n" if args.note else "")
    args.out.with_suffix(".md").write_text(text)
    args.out.with_suffix(".json").write_text(json.dumps(rows, indent=2) + "\n")
    print(text, end="")
    return 0
