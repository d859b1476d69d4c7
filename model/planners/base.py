"""What every planner is: a batch of scenes in, a batch of ego-frame trajectories out.

Batching is part of the interface because the server plans all worlds whose observations arrived
together in one call (one forward pass for a network).
"""

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from model.scene import RoadMap, SceneFrame

TRAJECTORY_STEPS = 12
TRAJECTORY_DT_S = 0.1


@dataclass(frozen=True)
class PlanningInput:
    """One world's request: the scene, its map, and a raster when the planner needs one.

    ``raster`` is (224, 224, 5) float32 in [0, 1] (see model.raster), rendered by the caller
    with the same code as training data, or sent pre-rendered by the world.
    """

    scene: SceneFrame
    road_map: RoadMap
    raster: np.ndarray | None = None


@runtime_checkable
class Planner(Protocol):
    """``plan`` returns (B, 12, 3) float64: x_m, y_m, yaw_rad of the ego at t = 0.1 s .. 1.2 s, ego frame."""

    name: str
    needs_raster: bool

    def plan(self, batch: list[PlanningInput]) -> np.ndarray: ...


def planning_input(planner: Planner, scene: SceneFrame, road_map: RoadMap,
                   raster: np.ndarray | None = None) -> PlanningInput:
    """``planner``'s request for ``scene``: the world's ``raster`` when it sent one, else one rendered here
    with the training data's code (model.raster) if the planner needs it."""
    if raster is None and planner.needs_raster:
        from model.raster import rasterize  # torch-free, but only raster planners pay its import

        raster = rasterize(scene, road_map)
    return PlanningInput(scene=scene, road_map=road_map, raster=raster)
