"""Deliberately broken plug-in planners, loaded by tests as ``--planner broken_planners:FACTORY``.

Each plans as constant velocity until a scene's ego drives at TRIGGER_SPEED_MPS; a batch holding such a
scene gets the planner's own misbehaviour (the shape, NaN, exception or delay its name says).
"""

import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from model.planners.base import PLANNER_API_VERSION, PlanningInput
from model.planners.constant_velocity import ConstantVelocityPlanner

TRIGGER_SPEED_MPS = 13.0
RELEASE_SLOW = threading.Event()  # the slow planner's triggered call returns when a test sets this


class BrokenPlanner(ConstantVelocityPlanner):
    api_version = PLANNER_API_VERSION

    def __init__(self, name: str, misbehave: Callable[[np.ndarray], object]) -> None:
        self.name = name
        self.misbehave = misbehave

    def plan(self, batch: list[PlanningInput]) -> object:
        plans = super().plan(batch)
        triggered = any(abs(item.scene.ego_speed_mps - TRIGGER_SPEED_MPS) < 1e-6 for item in batch)
        return self.misbehave(plans) if triggered else plans


def _with_nan(plans: np.ndarray) -> np.ndarray:
    plans = plans.copy()
    plans[0, 5, 1] = np.nan
    return plans


def _raise(plans: np.ndarray) -> np.ndarray:
    raise RuntimeError("deliberate failure\n(on two lines)")


def _slow(plans: np.ndarray) -> np.ndarray:
    RELEASE_SLOW.wait(timeout=60.0)
    return plans


def wrong_shape(checkpoint: Path | None) -> BrokenPlanner:
    return BrokenPlanner("broken-wrong-shape", lambda plans: plans[:, :, :2])


def nan(checkpoint: Path | None) -> BrokenPlanner:
    return BrokenPlanner("broken-nan", _with_nan)


def raises(checkpoint: Path | None) -> BrokenPlanner:
    return BrokenPlanner("broken-raises", _raise)


def not_an_array(checkpoint: Path | None) -> BrokenPlanner:
    return BrokenPlanner("broken-not-an-array", lambda plans: {"x": 1})


def slow(checkpoint: Path | None) -> BrokenPlanner:
    return BrokenPlanner("broken-slow", _slow)


def not_a_planner(checkpoint: Path | None) -> object:
    return object()


def old_api(checkpoint: Path | None) -> BrokenPlanner:
    planner = BrokenPlanner("broken-old-api", lambda plans: plans)
    planner.api_version = "0.9.0"
    return planner


def no_api_version(checkpoint: Path | None) -> ConstantVelocityPlanner:
    return ConstantVelocityPlanner()


class FlakyPlanner(ConstantVelocityPlanner):
    """Raises on every FLAKY_PERIOD-th call: a planner that fails now and then in a whole episode."""

    name = "broken-flaky"
    api_version = PLANNER_API_VERSION

    def __init__(self) -> None:
        self.calls = 0

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        self.calls += 1
        if self.calls % FLAKY_PERIOD == 0:
            raise RuntimeError(f"call {self.calls} fails")
        return super().plan(batch)


FLAKY_PERIOD = 10


def flaky(checkpoint: Path | None) -> FlakyPlanner:
    return FlakyPlanner()
