"""l5kit's closed-loop metrics of one replayed scene, the validators that fail a scene, and their rates over
many scenes (names are l5kit's metric names; ``world.replay`` drives the scenes).

Per scene, as l5kit's ``cle`` computes them:
- ``displacement_error_l2``: per frame, the L2 distance between the simulated and the logged ego;
- ``distance_to_reference_trajectory``: per frame of the first 80 % of the scene, the distance from the
  simulated ego to the nearest logged ego position of the whole scene;
- ``collision_front`` / ``_side`` / ``_rear``: per frame, the type of the first logged agent the ego's box
  overlaps (l5kit's rule: the ego side with the longest overlap decides), else nothing.
A scene *fails* a validator as l5kit's ``RangeValidator`` does with the thresholds of its closed-loop
examples: displacement error above 30 m, distance to the reference above 4 m, any collision frame.
Rates per 1000 miles count failed scenes over the simulated miles, with an exact Poisson 95 % interval.
"""

from collections.abc import Mapping

import numpy as np
from pydantic import BaseModel, Field

from model.evaluation.episodes import METRES_PER_MILE, miles_driven
from model.evaluation.intervals import garwood_interval
from unity_protocol.messages import CollisionType

REFERENCE_SCENE_FRACTION = 0.8  # l5kit's DistanceToRefTrajectoryMetric default
MAX_DISPLACEMENT_ERROR_M = 30.0  # l5kit's closed-loop examples' RangeValidator thresholds
MAX_DISTANCE_TO_REFERENCE_M = 4.0
VALIDATORS: tuple[str, ...] = (
    "displacement_error_l2",
    "distance_ref_trajectory",
    "collision_front",
    "collision_side",
    "collision_rear",
)


class ReplaySceneMetrics(BaseModel):
    """One replayed scene. Distances in metres; the per-frame series start at the scene's first frame."""

    scene_index: int
    steps: int = Field(ge=0)
    simulated_miles: float = Field(ge=0)
    displacement_error_l2_m: list[float]
    distance_to_reference_m: list[float]
    collision_frames: dict[CollisionType, int]
    failed: dict[str, bool] = Field(description="validator name -> the scene fails it")
    left_map_at_step: int | None = None


def scene_metrics(
    scene_index: int,
    simulated_xy_m: np.ndarray,
    logged_xy_m: np.ndarray,
    collision_frames: Mapping[CollisionType, int],
    left_map_at_step: int | None = None,
) -> ReplaySceneMetrics:
    """The metrics and validator outcomes of the simulated ego path (N, 2) against the scene's logged ego
    path (M >= N, 2), both world frame from the scene's first frame; ``collision_frames``: frames per type."""
    displacement = np.linalg.norm(simulated_xy_m - logged_xy_m[: len(simulated_xy_m)], axis=1)
    head = simulated_xy_m[: int(len(simulated_xy_m) * REFERENCE_SCENE_FRACTION)]
    to_reference = np.linalg.norm(head[:, None] - logged_xy_m[None], axis=-1).min(axis=1) if len(head) else np.zeros(0)
    failed = {
        "displacement_error_l2": bool(displacement.max() > MAX_DISPLACEMENT_ERROR_M),
        "distance_ref_trajectory": bool(len(to_reference) and to_reference.max() > MAX_DISTANCE_TO_REFERENCE_M),
        **{f"collision_{t.value}": collision_frames[t] > 0 for t in CollisionType},
    }
    return ReplaySceneMetrics(
        scene_index=scene_index,
        steps=len(simulated_xy_m) - 1,
        simulated_miles=miles_driven(simulated_xy_m),
        displacement_error_l2_m=displacement.tolist(),
        distance_to_reference_m=to_reference.tolist(),
        collision_frames=dict(collision_frames),
        failed=failed,
        left_map_at_step=left_map_at_step,
    )


class ValidatorRate(BaseModel):
    failed_scenes: int
    per_1000_miles: float
    interval_per_1000_miles: tuple[float, float]


class ReplaySummary(BaseModel):
    """All replayed scenes of one planner."""

    planner: str
    scenes: int
    steps: int
    simulated_miles: float
    displacement_error_l2_mean_m: float
    displacement_error_l2_max_m: float
    distance_to_reference_max_m: float
    scenes_that_left_the_map: int
    validators: dict[str, ValidatorRate]
    per_scene: list[ReplaySceneMetrics]


def summarize(planner: str, scenes: list[ReplaySceneMetrics]) -> ReplaySummary:
    miles = sum(s.simulated_miles for s in scenes)
    scale = 1000.0 / miles if miles > 0 else 0.0
    displacement = np.concatenate([s.displacement_error_l2_m for s in scenes]) if scenes else np.zeros(1)
    reference = np.concatenate([s.distance_to_reference_m for s in scenes] + [np.zeros(1)])
    validators = {}
    for name in VALIDATORS:
        count = sum(s.failed[name] for s in scenes)
        low, high = garwood_interval(count)
        validators[name] = ValidatorRate(
            failed_scenes=count, per_1000_miles=count * scale, interval_per_1000_miles=(low * scale, high * scale)
        )
    return ReplaySummary(
        planner=planner,
        scenes=len(scenes),
        steps=sum(s.steps for s in scenes),
        simulated_miles=miles,
        displacement_error_l2_mean_m=float(displacement.mean()),
        displacement_error_l2_max_m=float(displacement.max()),
        distance_to_reference_max_m=float(reference.max()),
        scenes_that_left_the_map=sum(s.left_map_at_step is not None for s in scenes),
        validators=validators,
        per_scene=scenes,
    )


def format_summary(summary: ReplaySummary) -> str:
    lines = [
        f"planner {summary.planner}: {summary.scenes} logged scenes, {summary.steps} steps, "
        f"{summary.simulated_miles:.3f} simulated miles ({summary.simulated_miles * METRES_PER_MILE:.0f} m)",
        f"displacement error L2: mean {summary.displacement_error_l2_mean_m:.2f} m, max "
        f"{summary.displacement_error_l2_max_m:.2f} m; distance to the logged path: max "
        f"{summary.distance_to_reference_max_m:.2f} m; scenes that left the map: "
        f"{summary.scenes_that_left_the_map}",
        f"{'validator':<26}{'failed scenes':>14}{'per 1000 miles':>16}   95 % interval",
    ]
    for name, rate in summary.validators.items():
        low, high = rate.interval_per_1000_miles
        lines.append(f"{name:<26}{rate.failed_scenes:>14}{rate.per_1000_miles:>16.1f}   [{low:.1f}, {high:.1f}]")
    return "\n".join(lines)
