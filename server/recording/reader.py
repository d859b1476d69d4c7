"""Reading a recording back: ``summarize_recording(path) -> RecordingSummary``, from the file alone.

It reads the rows that ``server.recording.paths`` defines (episodes, collisions, infractions, safety verdicts,
ends, errors) and counts steps from the speed series; files with or without their footer (a crashed run).
"""

from __future__ import annotations

import warnings
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field

from model.evaluation.infractions import INFRACTION_KINDS
from server.recording import paths
from server.recording.paths import EpisodeLeaf
from unity_protocol.messages import CollisionType, EpisodeEnd


class SafetySummary(BaseModel):
    """What the server's safety layer decided over one episode (present only where it ran)."""

    steps_checked: int = Field(0, description="steps with a safety verdict")
    replaced: int = Field(0, description="steps whose plan the layer replaced by its fallback (interventions)")
    reasons: dict[str, int] = Field(default_factory=dict, description="replaced steps by reason")
    min_ttc_s: float | None = Field(None, description="the smallest predicted time to collision of the episode")


class EpisodeSummary(BaseModel):
    """One world's episode as the file holds it. ``reported_*`` come from the world's EpisodeEnd."""

    world_id: str
    episode_id: int
    scenario: str | None = None
    seed: int | None = None
    planner: str | None = None
    steps: int = Field(0, description="steps recorded (distinct steps of signals/speed_mps/{w}/{e})")
    collisions: dict[str, int] = Field(default_factory=dict, description="recorded collision events by type")
    infractions: dict[str, int] | None = Field(
        None,
        description="recorded infractions by kind (model.evaluation.infractions); None where the recorder computed "
        "none (it had no map of the episode, the episode did not end, or the file is older than infractions)",
    )
    infraction_seconds: dict[str, float] | None = Field(None, description="the infractions' seconds by kind")
    safety: SafetySummary | None = Field(None, description="the safety layer's verdicts, where it ran")
    completed: bool = Field(False, description="an EpisodeEnd was recorded")
    reported_steps: int | None = None
    reported_miles: float | None = None
    reported_collisions: dict[str, int] | None = None


class RecordingSummary(BaseModel):
    """What an .rrd holds, read back from the file alone."""

    path: str
    application_id: str
    recording_id: str
    has_footer: bool = Field(description="False for a run that did not close (crash): readable, not verifiable")
    episodes: list[EpisodeSummary]
    total_steps: int
    collisions: dict[str, int]
    infractions: dict[str, int] = Field(
        default_factory=dict, description="recorded infractions by kind, the episodes that have them"
    )
    interventions: int = Field(0, description="plans the safety layer replaced, all episodes")
    planners: list[str]
    errors: int


def _column(batch: Any, name: str) -> list[Any]:
    """A column of a chunk's record batch as Python values, one per row (None where absent)."""
    names = batch.schema.names
    return batch.column(names.index(name)).to_pylist() if name in names else [None] * batch.num_rows


def _first(values: list[Any] | None) -> Any:
    """AnyValues store every value as a one-element list."""
    return values[0] if values else None


def _rows(batch: Any, row_type: type[paths.Row]) -> list[dict[str, Any]]:
    """The rows of ``row_type`` in a record batch: column -> value of each row."""
    columns = {name: _column(batch, name) for name in row_type.columns()}
    return [{name: values[i] for name, values in columns.items()} for i in range(batch.num_rows)]


class _Episode:
    """What the reader gathers for one ``/episodes/{w}/{e}`` key."""

    def __init__(self) -> None:
        self.summary = EpisodeSummary(world_id="", episode_id=0)
        self.collisions: Counter[str] = Counter()
        self.steps: set[int] = set()
        self.verdicts: list[dict[str, Any]] = []
        self.infractions: list[dict[str, Any]] = []
        self.driving = False

    def finish(self) -> EpisodeSummary:
        summary = self.summary
        summary.steps = len(self.steps)
        summary.collisions = {t.value: self.collisions.get(t.value, 0) for t in CollisionType}
        if self.driving or self.infractions:
            kinds = [str(_first(row["infraction_kind"])) for row in self.infractions]
            summary.infractions = {kind: kinds.count(kind) for kind in (*INFRACTION_KINDS, *sorted(set(kinds)))}
            seconds: defaultdict[str, float] = defaultdict(float)
            for kind, row in zip(kinds, self.infractions, strict=True):
                seconds[kind] += float(_first(row["infraction_seconds"]) or 0.0)
            summary.infraction_seconds = {kind: seconds[kind] for kind in summary.infractions}
        if self.verdicts:
            replaced = [v for v in self.verdicts if _first(v["safety_action"]) == "replaced"]
            ttcs = [ttc for v in self.verdicts if (ttc := _first(v["safety_ttc_s"])) is not None]
            summary.safety = SafetySummary(
                steps_checked=len(self.verdicts),
                replaced=len(replaced),
                reasons=dict(Counter(str(_first(v["safety_reason"])) for v in replaced)),
                min_ttc_s=min(ttcs) if ttcs else None,
            )
        return summary


class RecordingReadError(ValueError):
    """A file that is no Rerun recording (wrong header, no recording in it)."""


def summarize_recording(path: Path | str) -> RecordingSummary:
    """Read episodes, collisions, safety verdicts, ends and errors back from an .rrd (with or without footer)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        # A crashed run's file has no footer: the reader warns and scans the whole file instead.
        warnings.simplefilter("ignore")
        try:
            reader = RrdReader(path)
            store = reader.recordings()[0]
        except (RuntimeError, IndexError) as exc:  # the SDK's error for a file that is no .rrd, or holds none
            raise RecordingReadError(f"{path} is not a readable Rerun recording: {exc}") from None
        has_footer = True
        try:
            reader.store(store=store)
        except RuntimeError:
            has_footer = False
        chunks = reader.stream(store=store).filter(content=paths.SUMMARY_CONTENT).to_chunks()

    episodes: dict[str, _Episode] = defaultdict(_Episode)
    errors = 0
    for chunk in chunks:
        entity, batch = chunk.entity_path, chunk.to_record_batch()
        if paths.is_error(entity):
            errors += chunk.num_rows
        elif entity.startswith(paths.SPEED_PREFIX):
            # One speed row per recorded step.
            episodes[paths.episode_key_of_speed(entity)].steps.update(_column(batch, "step"))
        else:
            key, leaf = paths.episode_leaf(entity)
            _read_episode_chunk(episodes[key], leaf, batch)

    ordered = sorted(
        (e.finish() for e in episodes.values() if e.summary.world_id),
        key=lambda s: (s.world_id, s.episode_id),
    )
    return RecordingSummary(
        path=str(path),
        application_id=store.application_id,
        recording_id=store.recording_id,
        has_footer=has_footer,
        episodes=ordered,
        total_steps=sum(s.steps for s in ordered),
        collisions={t.value: sum(s.collisions[t.value] for s in ordered) for t in CollisionType},
        infractions=_total_infractions(ordered),
        interventions=sum(s.safety.replaced for s in ordered if s.safety is not None),
        planners=sorted({s.planner for s in ordered if s.planner}),
        errors=errors,
    )


def _total_infractions(episodes: list[EpisodeSummary]) -> dict[str, int]:
    total: Counter[str] = Counter()
    for e in episodes:
        total.update(e.infractions or {})
    return {kind: total[kind] for kind in (*INFRACTION_KINDS, *sorted(set(total) - set(INFRACTION_KINDS)))}


def _read_episode_chunk(episode: _Episode, leaf: EpisodeLeaf | None, batch: Any) -> None:
    if leaf is EpisodeLeaf.COLLISIONS:
        for row in _rows(batch, paths.CollisionRow):
            episode.collisions.update(str(name) for name in row["collision_type"] or [])
    elif leaf is EpisodeLeaf.SAFETY:
        episode.verdicts += _rows(batch, paths.SafetyRow)
    elif leaf is EpisodeLeaf.INFRACTIONS:
        episode.infractions += _rows(batch, paths.InfractionRow)
    elif leaf is EpisodeLeaf.DRIVING:
        episode.driving = True
    elif leaf is EpisodeLeaf.END:
        for row in _rows(batch, paths.EndRow):
            _read_episode_end(episode.summary, str(_first(row["episode_end"])))
            episode.summary.planner = episode.summary.planner or _first(row["planner"])
    else:
        _read_episode_rows(episode.summary, batch)


def _read_episode_rows(summary: EpisodeSummary, batch: Any) -> None:
    """Rows of ``episodes/{w}/{e}``: identity and, once the episode started, scenario, seed, planner."""
    for row in _rows(batch, paths.EpisodeRow):
        summary.world_id, summary.episode_id = str(_first(row["world_id"])), int(_first(row["episode_id"]))
        for name in ("scenario", "seed", "planner"):
            if (value := _first(row[name])) is not None:
                setattr(summary, name, value)


def _read_episode_end(summary: EpisodeSummary, end_json: str) -> None:
    """The world's EpisodeEnd: identity (if the start was never recorded) and its own metrics."""
    end = EpisodeEnd.model_validate_json(end_json)
    summary.world_id, summary.episode_id, summary.completed = end.world_id, end.episode_id, True
    summary.scenario = summary.scenario or end.scenario
    summary.seed = end.seed if summary.seed is None else summary.seed
    summary.reported_steps, summary.reported_miles = end.steps, end.miles
    summary.reported_collisions = {t.value: end.collisions.get(t, 0) for t in CollisionType}


def format_summary(summary: RecordingSummary) -> str:
    """A fixed-width table: one line per episode, then the totals (``replaced``: safety interventions, ``-``
    where no safety layer ran; ``infractions``: the kinds that occurred with their counts, ``none``, or ``-``
    where the recorder computed none)."""
    lines = [
        f"{summary.path}: application {summary.application_id}, recording {summary.recording_id}",
        "footer: present"
        if summary.has_footer
        else "footer: missing (the run did not close; `rerun rrd migrate FILE` adds one)",
        f"{'world':<16} {'episode':>7} {'scenario':<20} {'seed':>6} {'planner':<18} {'steps':>6} "
        f"{'front':>5} {'side':>5} {'rear':>5} {'replaced':>8}  end  infractions",
    ]
    for e in summary.episodes:
        ended = "yes" if e.completed else "no"
        if e.reported_collisions is not None and e.reported_collisions != e.collisions:
            ended += f" (world reports {e.reported_collisions})"
        replaced = "-" if e.safety is None else str(e.safety.replaced)
        lines.append(
            f"{e.world_id:<16} {e.episode_id:>7} {e.scenario or '?':<20} {'?' if e.seed is None else e.seed:>6} "
            f"{e.planner or '?':<18} {e.steps:>6} {e.collisions['front']:>5} {e.collisions['side']:>5} "
            f"{e.collisions['rear']:>5} {replaced:>8}  {ended}  {_counts(e.infractions)}"
        )
    c = summary.collisions
    safety = [e.safety for e in summary.episodes if e.safety is not None]
    lines.append(
        f"{len(summary.episodes)} episodes, {summary.total_steps} steps, planners "
        f"{', '.join(summary.planners) or '?'}; collisions front {c['front']}, side {c['side']}, "
        f"rear {c['rear']}; errors {summary.errors}"
    )
    measured = sum(e.infractions is not None for e in summary.episodes)
    if measured:
        lines.append(
            f"infractions: {_counts(summary.infractions)} ({measured} of {len(summary.episodes)} episodes measured)"
        )
    if safety:
        reasons: Counter[str] = Counter()
        for s in safety:
            reasons.update(s.reasons)
        why = ", ".join(f"{reason} {n}" for reason, n in sorted(reasons.items())) or "none"
        lines.append(
            f"safety layer: {summary.interventions} of {sum(s.steps_checked for s in safety)} plans replaced ({why})"
        )
    return "\n".join(lines)


def _counts(counts: dict[str, int] | None) -> str:
    """``off_road 1, speeding 2`` (the kinds that occurred), ``none``, or ``-`` where not measured."""
    if counts is None:
        return "-"
    return ", ".join(f"{kind} {n}" for kind, n in counts.items() if n) or "none"
