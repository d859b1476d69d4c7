"""A bird's-eye picture of an episode's start (``bcssn-sim scenario render``): the town's lanes and crosswalks, the
ego's route, the ego (green) and the agents (blue, numbered by track id) as their boxes, in a window of VIEW_M
around the ego, world frame north up (an agent outside the window is counted in the caption, not drawn)."""

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from model.polyline import pose_at
from unity_protocol.messages import VehicleParams
from world.scenarios import Scenario, town
from world.traffic import agent_boxes, initial_state

PIXELS_PER_M = 5.0
VIEW_M = (260.0, 180.0)  # width, height of the window around the ego's start
BACKGROUND_BGR = (40, 40, 40)
ROAD_BGR = (90, 90, 90)
ROUTE_BGR = (0, 160, 200)
CROSSWALK_BGR = (200, 200, 200)
EGO_BGR = (60, 200, 60)
AGENT_BGR = (220, 120, 40)


def render_start(scenario: Scenario) -> np.ndarray:
    """(H, W, 3) uint8 BGR picture of the scenario at time 0."""
    network = town()
    lanes = list(network.lanes.values())
    (ego_xy,), (ego_yaw,) = pose_at(scenario.ego_path, np.array([scenario.ego_s0_m]))
    low = ego_xy - 0.5 * np.array(VIEW_M)
    size = np.ceil(np.array(VIEW_M) * PIXELS_PER_M).astype(int)
    image = np.full((size[1], size[0], 3), BACKGROUND_BGR, dtype=np.uint8)

    def pixels(xy_m: np.ndarray) -> np.ndarray:
        """World metres to pixel rows (y up in the world, down in the image)."""
        px = (xy_m - low) * PIXELS_PER_M
        return np.stack([px[:, 0], size[1] - px[:, 1]], axis=1).round().astype(np.int32)

    for lane in lanes:
        outline = np.concatenate([lane.left_boundary, lane.right_boundary[::-1]])
        cv2.fillPoly(image, [pixels(outline)], ROAD_BGR)
    for crosswalk in network.crosswalks:
        cv2.polylines(image, [pixels(crosswalk)], True, CROSSWALK_BGR, 1)
    for lane in lanes:
        colour = ROUTE_BGR if lane.lane_id in scenario.route else (150, 150, 150)
        cv2.polylines(image, [pixels(lane.centerline)], False, colour, 1, cv2.LINE_AA)

    vehicle = VehicleParams()
    _box(image, pixels, ego_xy, float(ego_yaw), np.array([vehicle.length_m, vehicle.width_m]), EGO_BGR)
    boxes = agent_boxes(scenario.agent_table, initial_state(scenario.agents), 0.0)
    for spec, xy, yaw, extent in zip(scenario.agents, boxes.xy_m, boxes.yaw_rad, boxes.extent_m, strict=True):
        _box(image, pixels, xy, float(yaw), extent, AGENT_BGR)
        ((x, y),) = pixels(xy[None])
        cv2.putText(image, str(spec.track_id), (int(x) + 8, int(y) - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, AGENT_BGR, 1)
    label = (
        f"{scenario.name} seed {scenario.seed}: ego {scenario.ego_speed0_mps:.1f} m/s, {len(scenario.agents)} agents"
    )
    cv2.putText(image, label, (10, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return image


ToPixels = Callable[[np.ndarray], np.ndarray]


def _box(
    image: np.ndarray, pixels: ToPixels, xy_m: np.ndarray, yaw_rad: float, extent_m: np.ndarray, colour: tuple
) -> None:
    """A filled oriented box with a line from its centre to its front."""
    heading = np.array([np.cos(yaw_rad), np.sin(yaw_rad)])
    normal = np.array([-heading[1], heading[0]])
    half_length, half_width = 0.5 * float(extent_m[0]), 0.5 * float(extent_m[1])
    corners = [
        xy_m + a * half_length * heading + b * half_width * normal for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
    ]
    cv2.fillConvexPoly(image, pixels(np.array(corners)), colour)
    (x0, y0), (x1, y1) = pixels(np.array([xy_m, xy_m + half_length * heading])).tolist()
    cv2.line(image, (x0, y0), (x1, y1), (255, 255, 255), 1)


def write_png(scenario: Scenario, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), render_start(scenario)):
        raise OSError(f"could not write {path} (opencv refused the name or the place)")
    return path
