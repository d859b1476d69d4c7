"""Tables from evaluation results: the console table of one run, and the paper's Table 1 over several
(``bcssn-sim report``), where every rate shows its interval and rows whose total intervals overlap are
marked: a difference inside overlapping intervals is not a ranking."""

from pydantic import BaseModel

from model.evaluation.driving_summary import (
    NUPLAN_MULTIPLIERS,
    NUPLAN_WEIGHTED,
    SUMMARY_TERMS,
    DrivingSummary,
    MeanInterval,
    progress_vs_expert,
)
from model.evaluation.intervals import RatePer1000Miles
from model.evaluation.lane_keeping import LaneKeepingResponse
from model.evaluation.result import CollisionRates, EvalResult
from model.files import atomic_write

COLUMNS = ("front", "side", "rear", "total")


def _plural(count: int, one: str, many: str | None = None) -> str:
    return f"{count} {one if count == 1 else many or one + 's'}"


def format_table(result: EvalResult) -> str:
    """Plain text: per type the count, the miles, the rate per 1000 miles and its 95 % interval."""
    run, rates = result.run, result.collisions_per_1000_miles
    speed = "" if result.steps_per_s is None else f", {result.steps_per_s:.1f} steps/s"
    worlds = f"{_plural(run.worlds, 'world')} in {_plural(run.world_processes, 'process', 'processes')}"
    lines = [
        f"planner {result.name}: {len(result.episodes)} episodes, {result.steps} steps, {result.miles:.3f} miles "
        f"({worlds}{speed}), step latency p50 "
        f"{result.latency_ms.p50:.1f} ms, p99 {result.latency_ms.p99:.1f} ms",
        f"{'collisions':<12}{'count':>7}{'miles':>10}{'per 1000 mi':>13}{'95% interval (Garwood)':>26}",
    ]
    for column in COLUMNS:
        rate: RatePer1000Miles = getattr(rates, column)
        interval = "-" if rate.ci95_low is None else f"[{rate.ci95_low:.1f}, {rate.ci95_high:.1f}]"
        per_1000 = "-" if rate.per_1000_miles is None else f"{rate.per_1000_miles:.1f}"
        lines.append(f"{column:<12}{rate.count:>7}{rate.miles:>10.3f}{per_1000:>13}{interval:>26}")
    safety = result.interventions_per_1000_miles
    if safety is not None and safety.count and safety.per_1000_miles is not None:
        lines.append(
            f"{'interventions':<12}{safety.count:>7}{safety.miles:>10.3f}{safety.per_1000_miles:>13.1f}"
            f"{f'[{safety.ci95_low:.1f}, {safety.ci95_high:.1f}]':>26}  (plans the safety layer replaced)"
        )
    driving = result.driving
    if driving is not None:
        terms, fault = driving.terms, driving.at_fault_collisions_per_1000_miles
        lines.append(
            "driving (mean over episodes [95% bootstrap CI]): "
            + ", ".join(f"{DRIVING_COLUMNS[k].split(' [')[0]} {terms[k].cell()}" for k in DRIVING_COLUMNS)
            + f", at-fault collisions {fault.count} = {_rate_cell(fault)} /1000 mi"
        )
        lines.append(
            "  per episode: "
            + ", ".join(
                f"{label} {terms[k].cell()}"
                for k, label in (
                    ("off_road_s", "off-road s"),
                    ("off_lane_s", "off-lane s"),
                    ("wrong_way_s", "wrong-way s"),
                    ("speeding_s", "speeding s"),
                    ("comfortable", "comfortable"),
                    ("min_ttc_s", "min TTC s"),
                )
            )
            + f"; red lights: {terms['red_lights_run'].cell()}"
        )
    if not result.complete:
        lines.append(
            f"INCOMPLETE: written while the run went on (or it was stopped): episodes 0..{len(result.episodes) - 1} "
            "only, no server statistics"
        )
    if result.braked_steps:
        lines.append(
            f"WARNING: {result.braked_steps} of {result.steps} steps were braked by the world because the "
            "server's planner failed or overran its budget (BCSSN_PLANNER_BUDGET_MS; 0: none): that driving was "
            "not the planner's, so neither are the rates above"
        )
    if result.missing_episodes:
        lines.append(f"MISSING episodes (no world finished them): {result.missing_episodes}")
    if result.rerun_episodes:
        lines.append(f"re-run after a world process died: episodes {result.rerun_episodes}")
    return "\n".join(lines)


PAPER_COLUMN = "paper, on l5kit (not ours): total /1000 mi"


class TableRow(BaseModel):
    name: str
    planner: str
    checkpoint: str | None
    episodes: int
    steps: int
    miles: float
    collisions_per_1000_miles: CollisionRates
    ade_m: float | None
    fde_m: float | None
    displacement_steps: int | None = None  # the steps ADE and FDE are of: fewer than steps after a stopped part
    latency_ms_p50: float
    braked_steps: int = 0
    complete: bool = True
    interventions_per_1000_miles: RatePer1000Miles | None = None
    interventions_by_check: dict[str, int] = {}
    lane_keeping: LaneKeepingResponse | None = None
    total_overlaps_with: list[str]
    paper: str | None = None  # the published figure for this row (on l5kit, not ours), where one was given
    driving: DrivingSummary | None = None  # None: a result from before the driving metrics
    progress_vs_expert: MeanInterval | None = None  # against the expert's result over the same episodes, if given


class ScenarioRow(BaseModel):
    """One planner's episodes of one scenario: where its collisions (and its layer's replacements) happened."""

    name: str
    scenario: str
    episodes: int
    miles: float
    collisions_per_1000_miles: CollisionRates
    interventions_per_1000_miles: RatePer1000Miles | None = None  # None: no safety layer
    driving: DrivingSummary | None = None


class Table(BaseModel):
    rows: list[TableRow]
    note: str = ""
    by_scenario: list[ScenarioRow] = []
    metrics: bool = False  # a second table with every driving term (report --metrics)

    def write(self, path_without_suffix) -> str:
        """Writes PATH.md and PATH.json; returns the markdown."""
        text = markdown(self)
        atomic_write(path_without_suffix.with_suffix(".md"), text)
        atomic_write(path_without_suffix.with_suffix(".json"), self.model_dump_json(indent=2) + "\n")
        return text


def scenario_rows(result: EvalResult) -> list[ScenarioRow]:
    """``result``'s episodes split by scenario (in the suite's order of first appearance)."""
    scenarios = list(dict.fromkeys(e.scenario for e in result.episodes))
    layered = result.layer_replacements() is not None
    rows = []
    for scenario in scenarios:
        episodes = [e for e in result.episodes if e.scenario == scenario]
        miles = sum(e.miles for e in episodes)
        rows.append(
            ScenarioRow(
                name=result.name,
                scenario=scenario,
                episodes=len(episodes),
                miles=miles,
                collisions_per_1000_miles=CollisionRates.of(episodes),
                interventions_per_1000_miles=(
                    RatePer1000Miles.of(sum(e.interventions for e in episodes), miles) if layered else None
                ),
                driving=DrivingSummary.of(episodes),
            )
        )
    return rows


def table(
    results: list[EvalResult],
    lane_keeping: list[LaneKeepingResponse] | None = None,
    note: str = "",
    paper: dict[str, str] | None = None,
    by_scenario: bool = False,
    metrics: bool = False,
) -> Table:
    """One row per result, in the given order; ``lane_keeping``: one probe per result; ``paper``: row name ->
    the published figure, kept in a column of its own."""
    if lane_keeping is not None and len(lane_keeping) != len(results):
        raise ValueError(
            f"{len(lane_keeping)} lane-keeping files for {len(results)} eval results: give one per planner"
        )
    names = [r.name for r in results]
    if len(set(names)) != len(names):
        raise ValueError(f"two results share a row name in {names}: give them labels (eval --label)")
    paper = paper or {}
    unknown = sorted(set(paper) - set(names))
    if unknown:
        raise ValueError(f"--paper names rows that are not in the table: {unknown}; the rows are {names}")
    probes: list[LaneKeepingResponse | None] = list(lane_keeping) if lane_keeping else [None] * len(results)
    expert = _expert_of(results)
    rows = []
    for result, probe in zip(results, probes, strict=True):
        total = result.collisions_per_1000_miles.total
        overlapping = [
            other.name
            for other in results
            if other is not result and total.overlaps(other.collisions_per_1000_miles.total)
        ]
        displacement = result.displacement
        rows.append(
            TableRow(
                name=result.name,
                planner=result.planner,
                checkpoint=result.checkpoint,
                episodes=len(result.episodes),
                steps=result.steps,
                miles=result.miles,
                collisions_per_1000_miles=result.collisions_per_1000_miles,
                ade_m=None if displacement is None else displacement.ade_m,
                fde_m=None if displacement is None else displacement.fde_m,
                displacement_steps=None if displacement is None else displacement.steps_compared,
                latency_ms_p50=result.latency_ms.p50,
                braked_steps=result.braked_steps,
                complete=result.complete,
                interventions_per_1000_miles=result.layer_replacements(),
                interventions_by_check=result.interventions_by_check,
                lane_keeping=probe,
                total_overlaps_with=overlapping,
                paper=paper.get(result.name),
                driving=result.driving,
                progress_vs_expert=(
                    None
                    if expert is None or result.driving is None
                    else progress_vs_expert(result.episodes, expert.episodes)
                ),
            )
        )
    return Table(
        rows=rows,
        note=note,
        by_scenario=[row for r in results for row in scenario_rows(r)] if by_scenario else [],
        metrics=metrics,
    )


def _expert_of(results: list[EvalResult]) -> EvalResult | None:
    """The expert's result among ``results`` (planner "expert"), the reference of progress vs the expert."""
    return next((r for r in results if r.planner == "expert" and r.driving is not None), None)


DRIVING_COLUMNS = {  # headline driving columns of the main and the scenario tables
    "route_completion": "route completion [95% CI]",
    "nuplan_score": "nuPlan score [95% CI]",
    "carla_driving_score": "CARLA driving score [95% CI]",
}


def _driving_cells(driving: DrivingSummary | None) -> list[str]:
    if driving is None:
        return ["-"] * (len(DRIVING_COLUMNS) + 1)
    rate = driving.at_fault_collisions_per_1000_miles
    return [*(driving.terms[k].cell() for k in DRIVING_COLUMNS), f"{rate.count} = {_rate_cell(rate)}"]


def _metrics_markdown(columns: list[tuple[str, DrivingSummary | None, MeanInterval | None]]) -> str:
    """Every driving term (rows) of every planner or planner and scenario (columns), with its interval."""
    head = ["driving term (mean [95% CI])", *(name for name, _, _ in columns)]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * len(columns)]

    def row(label: str, cells: list[str]) -> None:
        lines.append("| " + " | ".join([label, *cells]) + " |")

    row("episodes", [str(d.episodes) if d else "-" for _, d, _ in columns])
    for term in SUMMARY_TERMS:
        row(term, [d.terms[term].cell() if d and term in d.terms else "-" for _, d, _ in columns])
    for group, keys in (("nuplan_multipliers", NUPLAN_MULTIPLIERS), ("nuplan_weighted", NUPLAN_WEIGHTED)):
        for key in keys:
            row(
                f"nuPlan {group.split('_')[1]}: {key}",
                [d and getattr(d, group)[key].cell() or "-" for _, d, _ in columns],
            )
    row(
        "at-fault collisions /1000 mi [95% CI, Garwood]",
        [_rate_cell(d.at_fault_collisions_per_1000_miles) if d else "-" for _, d, _ in columns],
    )
    row(
        "min TTC s: p5 / p50 / p95 of episodes",
        [
            " / ".join(f"{v:.2f}" for v in d.min_ttc_quantiles_s.values()) if d and d.min_ttc_quantiles_s else "-"
            for _, d, _ in columns
        ],
    )
    if any(p is not None for _, _, p in columns):
        row("progress vs expert (same episodes)", [p.cell() if p else "-" for _, _, p in columns])
    return "\n".join(lines) + "\n"


def markdown(data: Table) -> str:
    probed = any(row.lane_keeping is not None for row in data.rows)
    layered = any(r.interventions_per_1000_miles is not None for r in data.rows)
    head = [
        "planner",
        *(f"{c} /1000 mi [95% CI]" for c in COLUMNS),
        "collisions f/s/r",
        "miles",
        "episodes",
        "ADE m",
        "FDE m",
        "step p50 ms",
        "total CI overlaps",
    ]
    if layered:  # a safety layer replaced plans somewhere: how often, beside the collisions it is there to avoid
        head.append("plans replaced /1000 mi [95% CI]")
    driven = any(row.driving is not None for row in data.rows)
    if driven:
        head += [*DRIVING_COLUMNS.values(), "at-fault collisions /1000 mi [95% CI]"]
    published = any(row.paper is not None for row in data.rows)
    if published:
        head.append(PAPER_COLUMN)
    if probed:
        head += ["lane keeping: y per m offset", "y per rad heading"]
    left = {"planner", "total CI overlaps"}  # text columns; the figures are right-aligned
    lines = ["| " + " | ".join(head) + " |", "|" + "".join("---|" if h in left else "---:|" for h in head)]
    for row in data.rows:
        rates = row.collisions_per_1000_miles
        cells = [
            _name_cell(row),
            *(_rate_cell(getattr(rates, c)) for c in COLUMNS),
            f"{rates.front.count}/{rates.side.count}/{rates.rear.count}",
            f"{row.miles:.2f}",
            str(row.episodes),
            _optional(row.ade_m) + _coverage(row),
            _optional(row.fde_m),
            f"{row.latency_ms_p50:.1f}",
            ", ".join(row.total_overlaps_with) or "none (ranked)",
        ]
        if layered:
            replaced = row.interventions_per_1000_miles
            cells.append("-" if replaced is None else f"{replaced.count} = {_rate_cell(replaced)}")
        if driven:
            cells += _driving_cells(row.driving)
        if published:
            cells.append(row.paper or "-")
        if probed:
            probe = row.lane_keeping
            cells += (
                ["-", "-"] if probe is None else [f"{probe.offset_gain:+.2f}", f"{probe.heading_gain_per_rad:+.1f}"]
            )
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    if data.by_scenario:
        text += "\n" + _scenario_markdown(data.by_scenario)
    if data.metrics:
        columns = [(row.name, row.driving, row.progress_vs_expert) for row in data.rows]
        columns += [(f"{row.name}: {row.scenario}", row.driving, None) for row in data.by_scenario]
        text += "\n" + _metrics_markdown(columns)
    return text + (f"\n{data.note}\n" if data.note else "")


def _scenario_markdown(rows: list[ScenarioRow]) -> str:
    layered = any(row.interventions_per_1000_miles is not None for row in rows)
    head = ["planner", "scenario", "episodes", "miles", "collisions f/s/r", "total /1000 mi [95% CI]"]
    head += ["plans replaced /1000 mi [95% CI]"] if layered else []
    driven = any(row.driving is not None for row in rows)
    head += [*DRIVING_COLUMNS.values(), "at-fault collisions /1000 mi [95% CI]"] if driven else []
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    for row in rows:
        rates = row.collisions_per_1000_miles
        cells = [
            row.name,
            row.scenario,
            str(row.episodes),
            f"{row.miles:.2f}",
            f"{rates.front.count}/{rates.side.count}/{rates.rear.count}",
            _rate_cell(rates.total),
        ]
        if layered:
            replaced = row.interventions_per_1000_miles
            cells.append("-" if replaced is None else f"{replaced.count} = {_rate_cell(replaced)}")
        if driven:
            cells += _driving_cells(row.driving)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _name_cell(row: TableRow) -> str:
    marks = [] if row.complete else ["incomplete run"]
    if row.braked_steps:
        marks.append(f"NOT the planner's alone: {row.braked_steps} braked steps")
    return row.name + "".join(f" ({mark})" for mark in marks)


def _rate_cell(rate: RatePer1000Miles) -> str:
    if rate.per_1000_miles is None:
        return "-"
    return f"{rate.per_1000_miles:.0f} [{rate.ci95_low:.0f}, {rate.ci95_high:.0f}]"


def _optional(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _coverage(row: TableRow) -> str:
    """How few of the row's steps its displacement errors are of, where they are not of all of them (a whole run
    compares a few more than it keeps: the episodes still driving when it ended)."""
    covered = row.displacement_steps
    return "" if covered is None or covered >= row.steps else f" ({covered:,} of {row.steps:,} steps)"
