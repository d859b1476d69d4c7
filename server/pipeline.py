"""One batched planning step: observations -> scenes (-> camera perception) -> rasters -> planner -> controls.

All worlds whose requests arrived together go through ``plan_batch`` at once, so a network planner
runs one forward pass per batch. The planner may be anyone's (a plug-in): ``PlannerGuard`` turns its
misbehaviour into a typed ``PlannerError`` for the worlds of the batch, never into a dead server.
"""

import queue
import threading
import time
import weakref
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TypeGuard

import numpy as np

from bridge.convert import scene_from_observation, trajectory_to_world, waypoints
from dynamics import ControllerMemory, TrajectoryController, VehicleState
from dynamics import forces as vehicle_forces
from dynamics.controller import ControlResult
from model.evaluation.displacement import displacement_errors
from model.planners.base import Planner, PlanningInput, planner_history, planning_input
from model.planners.safety import SafetyDecision, SafetyLayer
from model.scene import RoadMap, SceneFrame
from server.history import HistoryBuffer
from server.perception import CameraTracker
from unity_protocol.errors import ErrorCode, ProtocolError, bounded
from unity_protocol.messages import TRAJECTORY_DT_S, Action, Controls, Observation, SafetyVerdict, VehicleParams


@dataclass(frozen=True)
class StepRequest:
    observation: Observation
    road_map: RoadMap
    vehicle: VehicleParams
    controller_memory: ControllerMemory = ControllerMemory()
    scene: SceneFrame | None = field(default=None, kw_only=True)  # a pool batch's scene, from its columns
    camera_tracker: CameraTracker | None = None  # set: plan on the camera's detections, not privileged agents
    history: HistoryBuffer | None = None  # the world's past scenes, for a planner that reads history


@dataclass(frozen=True)
class StepResult:
    observation: Observation
    trajectory_ego: np.ndarray  # (12, 3) x_m, y_m, yaw_rad
    trajectory_world: np.ndarray  # (12, 3)
    controls: Controls
    latency_ms: float
    safety: SafetyVerdict | None
    scene: SceneFrame
    raster: np.ndarray | None
    vehicle_state: VehicleState  # what the controls were computed from
    vehicle: VehicleParams
    controller_memory: ControllerMemory
    displacement_m: tuple[float, float] | None = None  # (ADE, FDE) against the reference planner's plan
    safety_checks: tuple[str, ...] = ()  # what made the safety layer replace the plan (SafetyDecision.checks)

    @cached_property
    def forces_n(self) -> dict[str, float]:
        """The controls' forces and the resistances at the vehicle now (N), computed when asked (the recorder)."""
        forces = vehicle_forces(self.vehicle_state, self.controls, self.vehicle, self.observation.environment)
        return {
            "drive": forces.drive_n,
            "brake": forces.brake_n,
            "drag": forces.drag_n,
            "rolling": forces.rolling_n,
            "grade": forces.grade_n,
        }

    @cached_property
    def action(self) -> Action:
        """The world's Action, made when asked: a pool's ActionBatch takes the arrays and needs none."""
        obs = self.observation
        return Action(
            world_id=obs.world_id,
            episode_id=obs.episode_id,
            step=obs.step,
            trajectory_ego=waypoints(self.trajectory_ego),
            trajectory_world=waypoints(self.trajectory_world),
            controls=self.controls,
            planner_latency_ms=self.latency_ms,
            safety=self.safety,
        )


class PlanningPipeline:
    """Stateless apart from the planner and the controller. Rasters are rendered only for planners
    that need them (the recorder renders its own, off this path)."""

    def __init__(self, planner: Planner, reference: Planner | None = None, budget_ms: float = 0.0) -> None:
        self.planner = planner
        self.reference = reference
        self.guard = PlannerGuard(planner, budget_ms)
        self.controller = TrajectoryController()
        self.history = planner_history(planner)

    def plan_batch(self, requests: list[StepRequest]) -> list[StepResult]:
        """One result per request; raises PlannerError (for all of them) when the planner misbehaves."""
        started = time.perf_counter()
        scenes = [self._scene(r) for r in requests]
        inputs = [
            planning_input(self.planner, s, r.road_map, r.observation.raster, r.vehicle, self._history(r, s))
            for r, s in zip(requests, scenes, strict=True)
        ]
        trajectories = self.guard.plan(inputs)
        latency_ms = (time.perf_counter() - started) * 1e3
        decisions = safety_decisions(self.planner, len(inputs))
        states = [_vehicle_state(r.observation) for r in requests]
        controls = self.controller.compute_batch(
            trajectories,
            states,
            [r.vehicle for r in requests],
            [r.observation.environment for r in requests],
            TRAJECTORY_DT_S,
            [r.controller_memory for r in requests],
        )
        results = [
            self._result(r, i.scene, i.raster, t, latency_ms, d, state, control)
            for r, i, t, d, state, control in zip(
                requests, inputs, trajectories, decisions, states, controls, strict=True
            )
        ]
        if self.reference is None:
            return results
        errors = displacement_errors(trajectories, np.asarray(self.reference.plan(inputs)))
        return [replace(result, displacement_m=error) for result, error in zip(results, errors, strict=True)]

    def _history(self, request: StepRequest, scene: SceneFrame) -> tuple[SceneFrame | None, ...]:
        """The past frames the planner asked for, from the world's buffer (which then keeps ``scene``)."""
        if request.history is None or self.history.num_frames == 0:
            return ()
        return request.history.observe(scene, self.history.num_frames, self.history.step_size)

    def _scene(self, request: StepRequest) -> SceneFrame:
        if request.scene is not None:
            return request.scene
        obs = request.observation
        if request.camera_tracker is not None and obs.camera is not None:
            return scene_from_observation(obs, request.camera_tracker.agents(obs.camera, obs.sim_time_s))
        return scene_from_observation(obs)

    def _result(
        self,
        request: StepRequest,
        scene: SceneFrame,
        raster: np.ndarray | None,
        trajectory: np.ndarray,
        latency_ms: float,
        decision: SafetyDecision | None,
        state: VehicleState,
        control: ControlResult,
    ) -> StepResult:
        obs = request.observation
        return StepResult(
            observation=obs,
            trajectory_ego=trajectory,
            trajectory_world=trajectory_to_world(trajectory, scene.ego_xy_m, scene.ego_yaw_rad),
            controls=control.controls,
            latency_ms=latency_ms,
            safety=None
            if decision is None
            else SafetyVerdict(action=decision.action, reason=bounded(decision.reason, 256), ttc_s=decision.ttc_s),
            scene=scene,
            raster=raster,
            vehicle_state=state,
            vehicle=request.vehicle,
            controller_memory=control.memory,
            safety_checks=() if decision is None else decision.checks,
        )


def _vehicle_state(obs: Observation) -> VehicleState:
    ego = obs.ego
    return VehicleState.from_world_velocity(
        ego.x_m, ego.y_m, ego.yaw_rad, ego.vx_mps, ego.vy_mps, ego.yaw_rate_radps, ego.steering_rad
    )


def has_safety_layer(planner: Planner) -> TypeGuard[SafetyLayer]:
    """Whether ``planner``'s plans pass through a safety layer (``--safety``, or a planner built behind one)."""
    return isinstance(planner, SafetyLayer)


def safety_decisions(planner: Planner, count: int) -> list[SafetyDecision | None]:
    """What a safety layer decided for each plan of the batch just planned (None without a layer)."""
    if not has_safety_layer(planner) or len(planner.last_decisions) != count:
        return [None] * count
    return list(planner.last_decisions)


class PlannerError(ProtocolError):
    """The planner failed a batch (code PLANNER_FAILED) or exceeded its budget (PLANNER_TIMEOUT); the message
    names the planner and what it did, in one line."""


class PlannerGuard:
    """Calls the planner and checks what it returns: (B, 12, 3), finite, in the budget.

    With a budget (ms > 0) each call runs on a worker thread and the caller waits at most that long; a call
    that overruns is abandoned (Python cannot stop it), its result dropped when it comes, and until it has
    returned every batch is answered PLANNER_TIMEOUT at once, so the server keeps answering. Budget 0:
    called in the caller's thread, no time limit.
    """

    def __init__(self, planner: Planner, budget_ms: float = 0.0) -> None:
        self.planner = planner
        self.budget_ms = budget_ms
        self._worker = _Worker() if budget_ms > 0 else None
        self._overrun: tuple[Future, float] | None = None  # the abandoned call and when it started (perf_counter)

    def plan(self, inputs: list[PlanningInput]) -> np.ndarray:
        """(B, 12, 3) float64 plans for ``inputs``, or PlannerError."""
        try:
            raw = self._call(inputs)
        except PlannerError:
            raise
        except Exception as exc:  # anything a plug-in raises is its failure, not the server's
            raise self._error(ErrorCode.PLANNER_FAILED, f"raised {type(exc).__name__}: {_one_line(exc)}") from exc
        return self._checked(raw, len(inputs))

    def _call(self, inputs: list[PlanningInput]) -> object:
        if self._worker is None:
            return self.planner.plan(inputs)
        if self._overrun is not None:
            future, started = self._overrun
            if not future.done():
                raise self._error(
                    ErrorCode.PLANNER_TIMEOUT,
                    f"is still in a call that overran its "
                    f"{self.budget_ms:g} ms budget {time.perf_counter() - started:.1f} s ago",
                )
            self._overrun = None
        started = time.perf_counter()
        future = self._worker.submit(self.planner.plan, inputs)
        try:
            return future.result(timeout=self.budget_ms / 1e3)
        except FutureTimeout:
            self._overrun = (future, started)
            raise self._error(
                ErrorCode.PLANNER_TIMEOUT,
                f"took longer than its {self.budget_ms:g} ms budget for a batch of {len(inputs)}",
            ) from None

    def _checked(self, raw: object, batch: int) -> np.ndarray:
        try:
            plans = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise self._error(
                ErrorCode.PLANNER_FAILED,
                f"returned a {type(raw).__name__} that is not a numeric array: {_one_line(exc)}",
            ) from None
        if plans.shape != (batch, 12, 3):
            raise self._error(
                ErrorCode.PLANNER_FAILED,
                f"returned shape {plans.shape} for a batch of {batch}, expected ({batch}, 12, 3)",
            )
        bad_rows = np.flatnonzero(~np.isfinite(plans).all(axis=(1, 2)))
        if bad_rows.size:
            raise self._error(
                ErrorCode.PLANNER_FAILED,
                f"returned NaN or infinity in {bad_rows.size} of {batch} plans (rows {bad_rows[:8].tolist()})",
            )
        return plans

    def _error(self, code: ErrorCode, what: str) -> PlannerError:
        return PlannerError(code, f"planner {self.planner.name!r} {what}")


class _Worker:
    """One daemon thread running calls in order: a call that never returns cannot keep the process alive.
    The thread ends when its owner is collected."""

    def __init__(self) -> None:
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=_serve_calls, args=(self._calls,), name="bcssn-planner", daemon=True).start()
        weakref.finalize(self, self._calls.put, None)

    def submit(self, function: Callable, *args: object) -> Future:
        future: Future = Future()
        self._calls.put((future, function, args))
        return future


def _serve_calls(calls: queue.SimpleQueue) -> None:
    while (call := calls.get()) is not None:
        future, function, args = call
        if future.set_running_or_notify_cancel():
            try:
                future.set_result(function(*args))
            except BaseException as exc:  # handed to the waiting caller, who classifies it
                future.set_exception(exc)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 300 else text[:297] + "..."
