"""Synthetic steps for tests and benchmarks: an ego driving straight along +x at 10 m/s.

Step ``i`` is at ``0.1 i`` s with the ego at x = ``i`` m; its plan is twelve waypoints 1 m apart straight
ahead, its camera (when it has one) a forward one 1.5 m above the ego. What else a step carries (the
agents, the collisions, the image, the controls) is the caller's. Rasters are the caller's too: they
are drawn to suit what is tested or timed.
"""

from collections.abc import Sequence

import numpy as np

from unity_protocol import messages

STEP_S = 0.1
SPEED_MPS = 10.0
METRES_PER_MILE = 1609.344


def forward_camera(
    step: int, image: np.ndarray, focal_px: float, detections: Sequence[messages.PixelDetection] = ()
) -> messages.CameraFrame:
    """The ego's forward camera at ``step``, 1.5 m above it: camera z (forward) = world x, camera x (right)
    = -world y; the principal point at the centre of ``image``."""
    height, width = image.shape[:2]
    return messages.CameraFrame(
        intrinsics=messages.CameraIntrinsics(
            fx_px=focal_px, fy_px=focal_px, cx_px=width / 2, cy_px=height / 2, width_px=width, height_px=height
        ),
        pose=messages.CameraPose(rotation=((0, 0, 1), (-1, 0, 0), (0, -1, 0)), translation_m=(float(step), 0.0, 1.5)),
        image=image,
        detections=list(detections),
    )


def observation(
    world_id: str,
    episode_id: int,
    step: int,
    agents: Sequence[messages.AgentBox] = (),
    collisions: Sequence[messages.CollisionType] = (),
    camera: messages.CameraFrame | None = None,
) -> messages.Observation:
    """The world's observation at ``step``; ``collisions`` begin at this step, with tracks 1, 2, ..."""
    sim_time_s = STEP_S * step
    return messages.Observation(
        world_id=world_id,
        episode_id=episode_id,
        step=step,
        sim_time_s=sim_time_s,
        ego=messages.EgoState(x_m=float(step), y_m=0.0, yaw_rad=0.0, vx_mps=SPEED_MPS, vy_mps=0.0),
        agents=list(agents),
        collisions=[
            messages.CollisionEvent(track_id=i + 1, type=kind, sim_time_s=sim_time_s)
            for i, kind in enumerate(collisions)
        ],
        camera=camera,
    )


def episode_end(
    world_id: str,
    episode_id: int,
    steps: int,
    scenario: str = "synthetic",
    seed: int = 0,
    collisions: dict[messages.CollisionType, int] | None = None,
) -> messages.EpisodeEnd:
    """The world's report after ``steps`` steps of the synthetic drive (1 m a step, so its miles follow)."""
    return messages.EpisodeEnd(
        world_id=world_id,
        episode_id=episode_id,
        scenario=scenario,
        seed=seed,
        steps=steps,
        miles=steps * STEP_S * SPEED_MPS / METRES_PER_MILE,
        collisions=collisions or {},
    )


def action(
    obs: messages.Observation, drive_force_n: float, planner_latency_ms: float, steering_rad: float = 0.0
) -> messages.Action:
    """The planner's answer to ``obs``: straight on (the same twelve waypoints in both frames), no braking."""
    waypoints = [messages.Waypoint(x_m=obs.ego.x_m + i, y_m=0.0, yaw_rad=0.0) for i in range(1, 13)]
    return messages.Action(
        world_id=obs.world_id,
        episode_id=obs.episode_id,
        step=obs.step,
        trajectory_ego=waypoints,
        trajectory_world=waypoints,
        planner_latency_ms=planner_latency_ms,
        controls=messages.Controls(drive_force_n=drive_force_n, brake_force_n=0.0, steering_rad=steering_rad),
    )
