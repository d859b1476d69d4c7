"""l5kit's closed-loop validators on crafted paths: the thresholds of its examples, and rates with intervals."""

import numpy as np
import pytest

from model.evaluation.intervals import garwood_interval
from model.evaluation.l5kit_closed_loop import scene_metrics, summarize
from unity_protocol.messages import CollisionType

LOGGED = np.stack([np.arange(0.0, 101.0), np.zeros(101)], axis=1)  # 100 m straight ahead, 1 m a frame
NO_HITS = {t: 0 for t in CollisionType}


def _drive(offset_m: np.ndarray) -> np.ndarray:
    return LOGGED + np.stack([np.zeros(len(LOGGED)), offset_m], axis=1)


def test_a_path_on_the_log_fails_nothing():
    metrics = scene_metrics(3, LOGGED.copy(), LOGGED, NO_HITS)
    assert metrics.steps == 100 and metrics.simulated_miles == pytest.approx(100 / 1609.344)
    assert not any(metrics.failed.values())


def test_a_path_past_the_thresholds_fails_their_validators():
    drifting = scene_metrics(0, _drive(np.linspace(0.0, 31.0, len(LOGGED))), LOGGED, NO_HITS)
    assert drifting.failed["displacement_error_l2"] and drifting.failed["distance_ref_trajectory"]
    # 4.5 m beside the log only after 80 % of the scene: l5kit's reference metric does not look there
    late = np.where(np.arange(len(LOGGED)) > 85, 4.5, 0.0)
    assert not scene_metrics(0, _drive(late), LOGGED, NO_HITS).failed["distance_ref_trajectory"]
    side = scene_metrics(0, LOGGED.copy(), LOGGED, {**NO_HITS, CollisionType.SIDE: 1})
    assert side.failed["collision_side"] and not side.failed["collision_front"]


def test_rates_count_failed_scenes_over_the_simulated_miles_with_their_interval():
    scenes = [scene_metrics(i, LOGGED.copy(), LOGGED, {**NO_HITS, CollisionType.FRONT: i % 2}) for i in range(4)]
    summary = summarize("expert", scenes)
    front = summary.validators["collision_front"]
    miles = 4 * 100 / 1609.344
    assert front.failed_scenes == 2 and front.per_1000_miles == pytest.approx(2 * 1000 / miles)
    low, high = garwood_interval(2)
    assert front.interval_per_1000_miles == pytest.approx((low * 1000 / miles, high * 1000 / miles))
