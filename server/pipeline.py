"""One batched planning step: observations -> scenes (-> camera perception) -> rasters -> planner -> controls.

All worlds whose requests arrived together go through ``plan_batch`` at once, so a network planner
runs one forward pass per batch.
"""

import time
from dataclasses import dataclass, replace

import numpy as np

from bridge.convert import scene_from_observation, trajectory_to_world, waypoints
from model.evaluation.displacement import displacement_errors
from model.planners.base import Planner, planning_input
from model.scene import RoadMap, SceneFrame
from server.perception import CameraTracker
from dynamics import ControllerMemory, TrajectoryController, VehicleState
from dynamics import forces as vehicle_forces
from unity_protocol.messages import TRAJECTORY_DT_S, Action, Observation, VehicleParams


@dataclass(frozen=True)
class StepRequest:
    observation: Observation
    road_map: RoadMap
    vehicle: VehicleParams
    controller_memory: ControllerMemory = ControllerMemory()
    camera_tracker: CameraTracker | None = None  # set: plan on the camera's detections, not privileged agents


@dataclass(frozen=True)
class StepResult:
    action: Action
    scene: SceneFrame
    raster: np.ndarray | None
    forces_n: dict[str, float]
    controller_memory: ControllerMemory
    displacement_m: tuple[float, float] | None = None  # (ADE, FDE) against the reference planner's plan


class PlanningPipeline:
    """Stateless apart from the planner and the controller. Rasters are rendered only for planners
    that need them (the recorder renders its own, off this path)."""

    def __init__(self, planner: Planner, reference: Planner | None = None) -> None:
        self.planner = planner
        self.reference = reference
        self.controller = TrajectoryController()

    def plan_batch(self, requests: list[StepRequest]) -> list[StepResult]:
        started = time.perf_counter()
        scenes = [self._scene(r) for r in requests]
        inputs = [planning_input(self.planner, s, r.road_map, r.observation.raster) for r, s in zip(requests, scenes)]
        trajectories = np.asarray(self.planner.plan(inputs), dtype=np.float64)
        if trajectories.shape != (len(requests), 12, 3) or not np.isfinite(trajectories).all():
            raise RuntimeError(f"planner {self.planner.name} returned {trajectories.shape}, finite="
                               f"{np.isfinite(trajectories).all()}; expected ({len(requests)}, 12, 3) finite")
        latency_ms = (time.perf_counter() - started) * 1e3
        results = [self._result(r, i.scene, i.raster, t, latency_ms) for r, i, t in zip(requests, inputs, trajectories)]
        if self.reference is None:
            return results
        errors = displacement_errors(trajectories, np.asarray(self.reference.plan(inputs)))
        return [replace(result, displacement_m=error) for result, error in zip(results, errors)]

    def _scene(self, request: StepRequest) -> SceneFrame:
        obs = request.observation
        if request.camera_tracker is not None and obs.camera is not None:
            return scene_from_observation(obs, request.camera_tracker.agents(obs.camera, obs.sim_time_s))
        return scene_from_observation(obs)

    def _result(self, request: StepRequest, scene: SceneFrame, raster: np.ndarray | None, trajectory: np.ndarray,
                latency_ms: float) -> StepResult:
        obs = request.observation
        ego = obs.ego
        state = VehicleState.from_world_velocity(ego.x_m, ego.y_m, ego.yaw_rad, ego.vx_mps, ego.vy_mps,
                                                 ego.yaw_rate_radps, ego.steering_rad)
        control = self.controller.compute(trajectory, state, request.vehicle, obs.environment, TRAJECTORY_DT_S,
                                          request.controller_memory)
        forces = vehicle_forces(state, control.controls, request.vehicle, obs.environment)
        action = Action(
            world_id=obs.world_id, episode_id=obs.episode_id, step=obs.step,
            trajectory_ego=waypoints(trajectory),
            trajectory_world=waypoints(trajectory_to_world(trajectory, scene.ego_xy_m, scene.ego_yaw_rad)),
            controls=control.controls,
            planner_latency_ms=latency_ms,
        )
        forces_n = {"drive": forces.drive_n, "brake": forces.brake_n, "drag": forces.drag_n,
                    "rolling": forces.rolling_n, "grade": forces.grade_n}
        return StepResult(action=action, scene=scene, raster=raster, forces_n=forces_n,
                          controller_memory=control.memory)

