"""A planner plug-in written for the driving-metrics tests: it plans to stand where it is (every waypoint at the
ego's own position), so the ego brakes to a stop and stays there. Loaded like any plug-in given as
``package.module:factory``: ``--planner standstill_planner:stand_still`` with tests/ on the path."""

from pathlib import Path

import numpy as np

from model.planners.base import TRAJECTORY_STEPS, PlanningInput


class StandStillPlanner:
    """Twelve waypoints at (0, 0, 0) in the ego frame, for every world of the batch."""

    name, needs_raster, api_version = "standstill", False, "1.1.0"

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        return np.zeros((len(batch), TRAJECTORY_STEPS, 3))


def stand_still(checkpoint: Path | None = None) -> StandStillPlanner:
    """The factory (every factory is given ``--checkpoint``; this planner has no weights)."""
    return StandStillPlanner()
