"""A run's driving terms over its episodes, each with a 95 % interval.

Means of per-episode terms (fractions such as route completion, seconds, maxima, the composite scores) carry a
seeded percentile bootstrap over episodes: ``BOOTSTRAP_RESAMPLES`` resamples of the episodes with replacement
(numpy's default generator seeded with ``BOOTSTRAP_SEED``, the same resamples for every term), the interval
being the 2.5th and 97.5th percentiles of the resampled means; the same result file always gives the same
interval. Counts per 1000 miles (at-fault collisions) keep the exact Poisson interval (Garwood,
``model.evaluation.intervals``). A term no episode measured is reported as not measured, with the reason, never
as 0.
"""

from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, Field

from model.evaluation.driving import DrivingTerms, progress_ratio
from model.evaluation.episodes import EpisodeOutcome
from model.evaluation.intervals import CONFIDENCE, RatePer1000Miles

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0

# The per-episode terms a summary averages, in table order: the scores first, then their terms.
SUMMARY_TERMS: tuple[str, ...] = (
    "nuplan_score",
    "carla_driving_score",
    "route_completion",
    "route_progress_m",
    "carla_route_completion",
    "carla_infraction_penalty",
    "off_road_s",
    "off_lane_s",
    "wrong_way_s",
    "wrong_way_max_1s_m",
    "speeding_s",
    "speed_excess_mean_mps",
    "speed_excess_max_mps",
    "speed_limit_score",
    "red_lights_run",
    "stop_line_violations",
    "pedestrian_yield_failures",
    "comfortable",
    "comfort_within_fraction",
    "min_lon_accel_mps2",
    "max_lon_accel_mps2",
    "max_abs_lat_accel_mps2",
    "max_abs_yaw_rate_radps",
    "max_abs_yaw_accel_radps2",
    "max_abs_lon_jerk_mps3",
    "max_abs_mag_jerk_mps3",
    "min_ttc_s",
    "ttc_below_bound_s",
    "ttc_within_bound",
    "at_fault_collisions",
    "not_at_fault_collisions",
)
NUPLAN_MULTIPLIERS = ("no_at_fault_collisions", "drivable_area", "driving_direction", "making_progress")
NUPLAN_WEIGHTED = ("progress", "ttc", "speed_limit", "comfort")


class MeanInterval(BaseModel):
    """The mean of a term over the episodes that measured it, with its bootstrap 95 % interval; or why none did."""

    mean: float | None = None
    ci95_low: float | None = None
    ci95_high: float | None = None
    episodes: int = Field(0, ge=0, description="episodes that measured the term")
    not_measured: str | None = None

    def cell(self, digits: int = 2) -> str:
        if self.mean is None or self.ci95_low is None or self.ci95_high is None:
            return self.not_measured or "-"
        return f"{self.mean:.{digits}f} [{self.ci95_low:.{digits}f}, {self.ci95_high:.{digits}f}]"

    def overlaps(self, other: "MeanInterval") -> bool:
        if None in (self.ci95_low, self.ci95_high, other.ci95_low, other.ci95_high):
            return True
        return bool(self.ci95_low <= other.ci95_high and other.ci95_low <= self.ci95_high)  # type: ignore[operator]


def bootstrap_mean(values: Sequence[float], resamples: np.ndarray | None = None) -> MeanInterval:
    """Mean and seeded percentile-bootstrap 95 % interval of ``values`` (one per episode)."""
    data = np.asarray(values, dtype=np.float64)
    if not len(data):
        return MeanInterval()
    return bootstrap_means(data[None, :], _resamples(len(data)) if resamples is None else resamples)[0]


def bootstrap_means(data: np.ndarray, resamples: np.ndarray) -> list[MeanInterval]:
    """``bootstrap_mean`` of each row of ``data`` (K terms, n episodes) with the same resamples, in one pass: each
    row's numbers are those ``bootstrap_mean`` gives it alone (the means and percentiles run along each row)."""
    # np.take, not data[:, resamples]: that result has the terms innermost, and numpy sums its strided rows in
    # another order; take's rows are contiguous, summed as bootstrap_mean sums each term's
    means = np.take(data, resamples, axis=1).mean(axis=2)  # (K, resamples)
    alpha = 1.0 - CONFIDENCE
    low, high = np.percentile(means, [100 * alpha / 2, 100 * (1 - alpha / 2)], axis=1)
    centre, n = data.mean(axis=1), data.shape[1]
    return [
        MeanInterval(mean=float(m), ci95_low=float(lo), ci95_high=float(hi), episodes=n)
        for m, lo, hi in zip(centre, low, high, strict=True)
    ]


def _resamples(n: int) -> np.ndarray:
    return np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))


class DrivingSummary(BaseModel):
    """Every driving term of a run (or of one scenario's episodes): its mean and interval, or why not measured."""

    episodes: int = Field(ge=0)
    terms: dict[str, MeanInterval]
    nuplan_multipliers: dict[str, MeanInterval] = Field(default_factory=dict)
    nuplan_weighted: dict[str, MeanInterval] = Field(default_factory=dict)
    at_fault_collisions_per_1000_miles: RatePer1000Miles
    min_ttc_quantiles_s: dict[str, float] = Field(
        default_factory=dict, description="5th, 50th and 95th percentiles of the episodes' minimum time to collision"
    )
    interval: str = (
        f"means: percentile bootstrap over episodes, {BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}; "
        "at-fault collisions per 1000 miles: Garwood"
    )

    @classmethod
    def of(cls, episodes: Sequence[EpisodeOutcome]) -> "DrivingSummary | None":
        """None where no episode carries driving terms (a result from before them)."""
        scored = [(e, e.driving) for e in episodes if e.driving is not None]
        if not scored:
            return None
        drives: list[DrivingTerms] = [d for _, d in scored]
        columns: dict[tuple[str, str], list[float | None]] = {
            **{("terms", term): [getattr(d, term) for d in drives] for term in SUMMARY_TERMS},
            **{("multipliers", k): [d.nuplan_multipliers.get(k) for d in drives] for k in NUPLAN_MULTIPLIERS},
            **{("weighted", k): [d.nuplan_weighted.get(k) for d in drives] for k in NUPLAN_WEIGHTED},
        }
        # the terms every episode measured, in one pass with the same resamples for all
        complete = [key for key, values in columns.items() if None not in values]
        data = np.array([columns[key] for key in complete], dtype=np.float64).reshape(len(complete), len(drives))
        batch = dict(zip(complete, bootstrap_means(data, _resamples(len(drives))), strict=True))

        def summary(group: str, name: str) -> MeanInterval:
            if (group, name) in batch:
                return batch[group, name]
            measured = [v for v in columns[group, name] if v is not None]
            if measured:
                return bootstrap_mean(measured)  # some episodes measured it: their own resamples
            reason = next((d.not_measured[name] for d in drives if group == "terms" and name in d.not_measured), None)
            return MeanInterval(not_measured=reason or "not measured")

        minima = [d.min_ttc_s for d in drives if d.min_ttc_s is not None]
        return cls(
            episodes=len(drives),
            terms={term: summary("terms", term) for term in SUMMARY_TERMS},
            nuplan_multipliers={k: summary("multipliers", k) for k in NUPLAN_MULTIPLIERS},
            nuplan_weighted={k: summary("weighted", k) for k in NUPLAN_WEIGHTED},
            at_fault_collisions_per_1000_miles=RatePer1000Miles.of(
                int(sum(d.at_fault_collisions or 0 for d in drives)), sum(e.miles for e, _ in scored)
            ),
            min_ttc_quantiles_s=(
                dict(zip(("p5", "p50", "p95"), map(float, np.percentile(minima, [5, 50, 95])), strict=True))
                if minima
                else {}
            ),
        )


def progress_vs_expert(episodes: Sequence[EpisodeOutcome], expert: Sequence[EpisodeOutcome]) -> MeanInterval:
    """nuPlan's ego-to-expert progress ratio per episode (the same episode id in the expert's result), averaged
    with its bootstrap interval; not measured where no episode has both progresses."""
    by_id = {e.episode_id: e for e in expert}
    ratios = []
    for episode in episodes:
        other = by_id.get(episode.episode_id)
        if other is None or episode.driving is None or other.driving is None:
            continue
        if (episode.scenario, episode.seed) != (other.scenario, other.seed):
            continue
        ego, ref = episode.driving.route_progress_m, other.driving.route_progress_m
        if ego is not None and ref is not None:
            ratios.append(progress_ratio(ego, ref))
    if not ratios:
        return MeanInterval(not_measured="not measured (no expert result over the same episodes)")
    return bootstrap_mean(ratios)
