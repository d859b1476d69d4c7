"""Open-loop lane-keeping response: how a planner's plan answers an offset and a heading error.

At the start of some episodes of the suite (the ego on its lane centre, aligned with the lane) the ego is
moved sideways by ``d`` m and turned by ``psi`` rad, the planner plans once, and the lateral position of
the plan's last waypoint (ego frame, m, + left) is fitted as ``y_end = offset_gain * d + heading_gain * psi
+ bias``. A planner that keeps its lane answers a leftward offset by planning to the right: negative
gains (the expert: -0.65 per m, -14 per rad at 1.2 s). Gains near 0 mean the plan ignores where the lane
is, and in closed loop any bias then walks the ego out of its lane: the failure this probe was written
to find (networks trained with l5kit's unweighted loss, see the README's results).
"""

from dataclasses import asdict, dataclass

import numpy as np

from bridge.convert import road_map_from_message
from model.planners.base import Planner, planning_input
from world.loop import LOCAL_WORLD_ID
from world.recording import perturb
from world.scenarios import suite_schedule
from world.sim import MockWorld

OFFSETS_M = (-1.0, -0.5, 0.0, 0.5, 1.0)
HEADINGS_RAD = (-0.05, 0.0, 0.05)


@dataclass(frozen=True)
class LaneKeepingResponse:
    """Least-squares fit of the plan's last lateral position (m) over ``samples`` perturbed starts."""

    offset_gain: float  # m of planned lateral position per m of offset (left +)
    heading_gain_per_rad: float  # m of planned lateral position per rad of heading error (CCW +)
    bias_m: float
    residual_rms_m: float
    samples: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def lane_keeping_response(planner: Planner, episodes: int = 10, seed: int = 0,
                          offsets_m: tuple[float, ...] = OFFSETS_M,
                          headings_rad: tuple[float, ...] = HEADINGS_RAD) -> LaneKeepingResponse:
    """Perturb the first frame of ``episodes`` episodes of the suite (seeds ``seed``..) and fit the response."""
    world = MockWorld()
    rows, ends = [], []
    for episode_id, (scenario, episode_seed) in enumerate(suite_schedule("all", episodes, seed)):
        world.reset(scenario, episode_seed, episode_id)
        road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))
        start = world.ego
        batch = []
        for offset in offsets_m:
            for heading in headings_rad:
                world.set_ego(perturb(start, offset, heading))
                batch.append(planning_input(planner, world.scene(), road_map))
                rows.append((offset, heading, 1.0))
        ends.extend(planner.plan(batch)[:, -1, 1])
    design, y_end = np.array(rows), np.array(ends)
    coefficients, *_ = np.linalg.lstsq(design, y_end, rcond=None)
    residual = y_end - design @ coefficients
    return LaneKeepingResponse(offset_gain=float(coefficients[0]), heading_gain_per_rad=float(coefficients[1]),
                               bias_m=float(coefficients[2]), residual_rms_m=float(np.sqrt(np.mean(residual ** 2))),
                               samples=len(y_end))
