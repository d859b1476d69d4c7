"""The one typed result of an evaluation: ``bcssn-sim eval`` (and ``demo``, ``world``) write it,
``bcssn-sim report`` reads it. Episodes are listed in episode order with their outcomes, so two runs
can be compared episode by episode; the aggregate is computed from them, never typed in."""

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Final, Literal

import numpy as np
from pydantic import BaseModel, Field

from model.evaluation.displacement import DisplacementSummary
from model.evaluation.driving_summary import DrivingSummary
from model.evaluation.episodes import EpisodeMetrics, EpisodeOutcome
from model.evaluation.intervals import RatePer1000Miles
from model.files import CheckpointDigests, atomic_write
from unity_protocol.messages import CollisionType

RESULT_FORMAT: Final = "bcssn-sim-eval/1"


class CollisionRates(BaseModel):
    """Collisions per 1000 miles by l5kit's type, and all together, each with its count and interval."""

    front: RatePer1000Miles
    side: RatePer1000Miles
    rear: RatePer1000Miles
    total: RatePer1000Miles

    @classmethod
    def of(cls, episodes: Sequence[EpisodeOutcome]) -> "CollisionRates":
        miles = sum(e.miles for e in episodes)
        counts = {t: sum(e.collisions.get(t, 0) for e in episodes) for t in CollisionType}
        return cls(
            **{t.value: RatePer1000Miles.of(counts[t], miles) for t in CollisionType},
            total=RatePer1000Miles.of(sum(counts.values()), miles),
        )


class LatencySummary(BaseModel):
    """World-measured round trip of a step (observation out, action in), ms."""

    p50: float
    p99: float

    @classmethod
    def of(cls, latencies_ms: list[float]) -> "LatencySummary":
        if not latencies_ms:
            return cls(p50=0.0, p99=0.0)
        p50, p99 = np.percentile(np.asarray(latencies_ms), [50, 99])
        return cls(p50=float(p50), p99=float(p99))


class Batching(BaseModel):
    """How the server batched the planner: calls, and worlds per call on average."""

    batches: int = Field(ge=0)
    mean_batch_size: float = Field(ge=0)

    def and_then(self, later: "Batching | None") -> "Batching":
        """The batching of this run's part and a ``later`` part of it, as one."""
        if later is None or later.batches == 0:
            return self
        batches = self.batches + later.batches
        worlds = self.batches * self.mean_batch_size + later.batches * later.mean_batch_size
        return Batching(batches=batches, mean_batch_size=worlds / batches)


EPISODE_SETTINGS = ("scenario", "seed", "ego_model", "perception")
"""The settings that make episode i what it is (its scenario, seed, ego model and perception)."""


class RunSettings(BaseModel):
    """How the run was made. Episode i has scenario ``suite[i % len(suite)]`` (or ``scenario``) and seed
    ``seed + i``, whatever the number of worlds or processes."""

    scenario: str
    seed: int
    episodes_requested: int | None = None
    miles_target: float | None = None
    worlds: int = Field(1, ge=1)
    world_processes: int = Field(1, ge=1)
    ego_model: str = "kinematic"
    perception: str = "privileged"

    def episodes_differ_from(self, other: "RunSettings") -> list[str]:
        """The settings that give episode i another scenario, seed or world here than in ``other``."""
        return [f for f in EPISODE_SETTINGS if getattr(self, f) != getattr(other, f)]


class ResumeError(ValueError):
    """A result that a run cannot go on from: another planner, checkpoint or episode settings."""


class EvalResult(BaseModel):
    format: Literal["bcssn-sim-eval/1"] = RESULT_FORMAT
    planner: str
    label: str | None = Field(None, description="row name in a report (default: the planner)")
    checkpoint: str | None = None
    checkpoint_sha256: str | None = Field(
        None,
        description="SHA-256 of the checkpoint file the server planned with: what --resume compares, so that "
        "a result goes on with the same weights wherever they lie, and not with other weights at the same path",
    )
    checkpoint_config_sha256: str | None = Field(
        None,
        description="SHA-256 of the JSON config beside those weights (the network's settings and its raster "
        "geometry, which the weights alone do not fix): --resume compares it too",
    )
    run: RunSettings
    episodes: list[EpisodeOutcome]
    rerun_episodes: list[int] = Field(
        default_factory=list, description="episodes started again after the world process running them died"
    )
    missing_episodes: list[int] = Field(default_factory=list, description="episodes that no world could finish")
    episodes_beyond_target: int = Field(0, ge=0, description="finished after the mileage target was met: not counted")
    complete: bool = Field(
        True,
        description="False: written while the run went on, so that a run stopped early leaves episodes "
        "0 .. K-1 that had finished (no server statistics); the run's own end rewrites it complete",
    )
    braked_steps: int = Field(
        0, ge=0, description="steps the worlds braked through on planner errors (timeouts, failures): not the planner's"
    )
    steps: int = Field(ge=0)
    miles: float = Field(ge=0)
    collisions_per_1000_miles: CollisionRates
    interventions_per_1000_miles: RatePer1000Miles | None = Field(
        None,
        description="plans the server's safety layer replaced (0 where it never had to, or where none ran: see "
        "safety_layer and layer_replacements)",
    )
    interventions_by_check: dict[str, int] = Field(
        default_factory=dict,
        description="the server's count of the safety layer's replacements by what acted (collision, infeasible, "
        "retimed, escape; a plan retimed or replaced and then sped up counts under both)",
    )
    safety_layer: bool | None = Field(
        None,
        description="whether the server's planner passed its plans through a safety layer; None where the server "
        "did not say (a run stopped before its end, or a file from before this field)",
    )
    driving: DrivingSummary | None = Field(
        None,
        description="driving quality beyond collisions (route, lanes, rules, comfort, time to collision, fault, "
        "nuPlan's and CARLA's scores), every term with its interval; None in results from before it",
    )
    latency_ms: LatencySummary
    batching: Batching | None = None
    displacement: DisplacementSummary | None = None
    wall_s: float | None = None
    timed_steps: int | None = Field(
        None,
        description="the steps wall_s timed: those run in the parts that ended on their own (a part stopped by a "
        "signal writes no wall time); None in files from before this field",
    )
    resumed_at: list[int] = Field(
        default_factory=list,
        description="episode ids at which the run was resumed from its own earlier result (eval --resume); "
        "the latency summary covers only the steps run since the last of them, and batching and displacement "
        "only the parts that ended on their own (a stopped part wrote no server figures: see steps_compared)",
    )

    @classmethod
    def build(cls, planner: str, run: RunSettings, episodes: list[EpisodeMetrics], **fields) -> "EvalResult":
        """The aggregate of ``episodes`` (any order; stored in episode order)."""
        ordered = sorted(episodes, key=lambda e: e.episode_id)
        return cls(
            planner=planner,
            run=run,
            episodes=[e.outcome() for e in ordered],
            steps=sum(e.steps for e in ordered),
            braked_steps=sum(e.braked_steps for e in ordered),
            miles=sum(e.miles for e in ordered),
            collisions_per_1000_miles=CollisionRates.of(ordered),
            interventions_per_1000_miles=RatePer1000Miles.of(
                sum(e.interventions for e in ordered), sum(e.miles for e in ordered)
            ),
            driving=DrivingSummary.of(ordered),
            latency_ms=LatencySummary.of([ms for e in ordered for ms in e.step_latency_ms]),
            **fields,
        )

    @property
    def name(self) -> str:
        return self.label or self.planner

    def layer_replacements(self) -> RatePer1000Miles | None:
        """Plans the safety layer replaced per 1000 miles; None where no layer ran, so that a table can tell "no
        layer" from "a layer that replaced nothing". Where the server did not say, a layer ran if it replaced any."""
        rate = self.interventions_per_1000_miles
        layered = self.safety_layer
        if layered is None:
            layered = bool(self.interventions_by_check) or bool(rate and rate.count)
        return rate if layered else None

    def timing(self) -> tuple[int, float] | None:
        """(steps, seconds) of the parts whose wall time is known; None where none is, or for a resumed file from
        before ``timed_steps``, whose wall time is of its last part alone."""
        steps = self.timed_steps
        if steps is None and not self.resumed_at:
            steps = self.steps
        return None if steps is None or not self.wall_s else (steps, self.wall_s)

    @property
    def steps_per_s(self) -> float | None:
        timing = self.timing()
        return None if timing is None else timing[0] / timing[1]

    def finished_prefix(self) -> list[EpisodeMetrics]:
        """Episodes 0 .. K-1 up to the first one this result lacks (a missing or unfinished one): what a resumed
        run keeps; it runs the rest. Their step latencies were not kept."""
        by_id = {e.episode_id: e for e in self.episodes}
        prefix: list[EpisodeMetrics] = []
        while len(prefix) in by_id:
            prefix.append(EpisodeMetrics(**by_id[len(prefix)].model_dump()))
        return prefix

    def check_same_episodes(self, run: RunSettings) -> None:
        """Raise ResumeError unless ``run`` gives episode i the scenario, seed and world it had here."""
        differ = run.episodes_differ_from(self.run)
        if differ:
            raise ResumeError(
                "cannot resume: "
                + ", ".join(f"{f} {getattr(run, f)!r} (the result has {getattr(self.run, f)!r})" for f in differ)
            )

    def check_same_planner(self, planner: str, checkpoint: str | None, digests: CheckpointDigests) -> None:
        """Raise ResumeError unless ``planner`` (its server's name) with the same checkpoint made this result:
        the same bytes (weights, and config where the result names its digest) where the result names them,
        else (a result from before it did) the same path."""
        if planner != self.planner:
            raise ResumeError(f"cannot resume: planner {planner!r}; the result is of {self.planner!r}")
        if self.checkpoint_sha256 is not None:
            if digests.weights != self.checkpoint_sha256:
                raise ResumeError(
                    f"cannot resume: checkpoint {checkpoint!r} is other weights (sha256 {digests.weights}) than "
                    f"the result's {self.checkpoint!r} (sha256 {self.checkpoint_sha256})"
                )
        elif checkpoint != self.checkpoint:
            raise ResumeError(
                f"cannot resume: checkpoint {checkpoint!r}; the result is of {self.checkpoint!r} (it names no "
                "sha256, so only the same path is taken for the same weights)"
            )
        if self.checkpoint_config_sha256 is not None and digests.config != self.checkpoint_config_sha256:
            raise ResumeError(
                f"cannot resume: checkpoint {checkpoint!r} has another config beside its weights (sha256 "
                f"{digests.config}) than the result's (sha256 {self.checkpoint_config_sha256})"
            )

    def write(self, path: Path) -> None:
        atomic_write(path, self.model_dump_json(indent=2) + "\n")

    @classmethod
    def read(cls, path: Path) -> "EvalResult":
        return cls.model_validate_json(path.read_text())


class ProgressiveResult:
    """Writes ``build(episodes)`` of the finished prefix 0 .. K-1 to ``path``, marked incomplete, at most every
    ``every_s`` seconds while a run goes on: hours of evaluation stopped before their end are not lost."""

    def __init__(
        self,
        path: Path,
        build: Callable[[list[EpisodeMetrics]], "EvalResult"],
        every_s: float = 10.0,
        finished: Sequence[EpisodeMetrics] = (),
    ) -> None:
        self.path, self.build, self.every_s = path, build, every_s
        self._done: dict[int, EpisodeMetrics] = {m.episode_id: m for m in finished}
        self._written_at = time.monotonic()

    def add(self, metrics: EpisodeMetrics) -> None:
        self._done[metrics.episode_id] = metrics
        if time.monotonic() - self._written_at >= self.every_s:
            self._write()

    def _write(self) -> None:
        prefix: list[EpisodeMetrics] = []
        while len(prefix) in self._done:
            prefix.append(self._done[len(prefix)])
        if prefix:
            self.build(prefix).model_copy(update={"complete": False}).write(self.path)
        self._written_at = time.monotonic()
