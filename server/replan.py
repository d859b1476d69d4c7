"""Open-loop re-planning of a wire log: any planner on every logged observation, beside what the server answered.

Each logged episode goes through the server's own pipeline (``server.pipeline.PlanningPipeline``: the same
scene, raster, planner call and controller, the controller's memory and the camera tracker carried from step
to step as the server carried them), one step at a time in the order the server answered. Per step: the new
plan, the logged plan, their displacement (ADE / FDE over the 12 waypoints, ego frame), what the safety layer
would have said of the new plan (``model.planners.safety.check_plan``), and whether the new action is the
logged one to the byte. The action's ``planner_latency_ms`` is a wall-clock measurement, so it is the one field
compared as the logged value; every other byte of the encoded action must match.

No Zenoh here: the log is read with ``server.wirelog``; ``replan`` (the command) adds the Rerun recording.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydantic import BaseModel, Field

from bridge.convert import road_map_from_message
from dynamics import ControllerMemory
from model.evaluation.displacement import displacement_errors
from model.planners.base import Planner, PlanningInput
from model.planners.safety import SafetyConfig, check_plan
from server.perception import CameraTracker
from server.pipeline import PlanningPipeline, StepRequest, StepResult
from server.wirelog import LoggedEpisode, LoggedStep, planner_identity, software_versions, version_differences
from unity_protocol.codec import encode
from unity_protocol.messages import Action, ErrorMessage, SafetyVerdict, VehicleParams

Plan = list[tuple[float, float, float]]


class ReplannedStep(BaseModel):
    step: int
    sim_time_s: float
    new_plan: Plan = Field(description="x_m, y_m, yaw_rad of the 12 waypoints, ego frame")
    logged_plan: Plan | None = Field(description="the logged action's; None where the server refused the step")
    ade_m: float | None
    fde_m: float | None
    new_controls: tuple[float, float, float] = Field(description="drive N, brake N, steering rad")
    logged_controls: tuple[float, float, float] | None
    action_identical: bool = Field(description="the new action's bytes are the logged ones (latency aside)")
    logged_error: str | None = Field(None, description="the code of the server's refusal of this step")
    safety: SafetyVerdict = Field(description="the safety layer's verdict on the new plan")
    logged_safety: SafetyVerdict | None = Field(None, description="the verdict the logged action carried")


class ReplannedEpisode(BaseModel):
    log: str
    world_id: str
    episode_id: int
    scenario: str | None
    seed: int | None
    logged_planner: str | None
    steps: list[ReplannedStep]
    torn_bytes: int = Field(0, description="bytes at the end of the log file that were not a complete record")

    @property
    def identical_steps(self) -> int:
        return sum(s.action_identical for s in self.steps)


class ReplanResult(BaseModel):
    format: str = "bcssn-sim-replan/1"
    planner: str
    version_differences: list[str] = Field(
        description="what differs between the log's header and this run (software, weights, runtime): where a "
        "reproduction may legitimately fail"
    )
    episodes: list[ReplannedEpisode]

    @property
    def steps(self) -> int:
        return sum(len(e.steps) for e in self.episodes)

    @property
    def identical_steps(self) -> int:
        return sum(e.identical_steps for e in self.episodes)

    def summary(self) -> str:
        ades = [s.ade_m for e in self.episodes for s in e.steps if s.ade_m is not None]
        replaced = sum(s.safety.action == "replaced" for e in self.episodes for s in e.steps)
        lines = [
            f"replanned {self.steps} steps of {len(self.episodes)} episodes with {self.planner}: "
            f"{self.identical_steps} actions identical to the logged ones, {self.steps - self.identical_steps} differ",
        ]
        if ades:
            lines.append(
                f"displacement from the logged plans: mean ADE {np.mean(ades):.3f} m, max {np.max(ades):.3f} m; "
                f"the safety layer would have replaced {replaced} of the new plans"
            )
        lines += [f"version mismatch: {line}" for line in self.version_differences]
        torn = [e for e in self.episodes if e.torn_bytes]
        lines += [f"{e.log}: {e.torn_bytes} bytes after the last complete record (cut)" for e in torn]
        return "\n".join(lines)


StepHook = Callable[[LoggedEpisode, LoggedStep, StepResult, ReplannedStep], None]


def replan_episode(
    episode: LoggedEpisode, planner: Planner, on_step: StepHook | None = None, safety: SafetyConfig | None = None
) -> ReplannedEpisode:
    """Every answered step of ``episode`` through ``planner`` (see the module docstring)."""
    if episode.map_message is None:
        raise ValueError(f"{episode.path}: the log holds no map for episode {episode.episode_id}: nothing to plan on")
    road_map = road_map_from_message(episode.map_message)
    vehicle = episode.hello.vehicle if episode.hello is not None else VehicleParams()
    camera = episode.hello is not None and episode.hello.perception == "camera"
    pipeline = PlanningPipeline(planner)
    tracker = CameraTracker() if camera else None
    memory = ControllerMemory()  # as a new episode's map resets it on the server
    config = safety or SafetyConfig()
    steps = []
    for logged in episode.steps:
        request = StepRequest(logged.observation, road_map, vehicle, memory, tracker)
        result = pipeline.plan_batch([request])[0]
        if isinstance(logged.answer, Action):  # the server carried the memory on only from a step it answered
            memory = result.controller_memory
        step = _compare(logged, result, request, config)
        if on_step is not None:
            on_step(episode, logged, result, step)
        steps.append(step)
    return ReplannedEpisode(
        log=str(episode.path),
        world_id=episode.world_id,
        episode_id=episode.episode_id,
        scenario=episode.scenario,
        seed=episode.seed,
        logged_planner=episode.header.get("planner", {}).get("name"),
        steps=steps,
        torn_bytes=episode.torn_bytes,
    )


def _plan(action: Action) -> np.ndarray:
    return np.array([(w.x_m, w.y_m, w.yaw_rad) for w in action.trajectory_ego], dtype=np.float64)


def _controls(action: Action) -> tuple[float, float, float]:
    c = action.controls
    return (c.drive_force_n, c.brake_force_n, c.steering_rad)


def _compare(logged: LoggedStep, result: StepResult, request: StepRequest, config: SafetyConfig) -> ReplannedStep:
    new = result.action
    new_plan = _plan(new)
    item = PlanningInput(result.scene, request.road_map, result.raster, request.vehicle)
    decision = check_plan(new_plan, item, config)
    verdict = SafetyVerdict(action=decision.action, reason=decision.reason[:256], ttc_s=decision.ttc_s)
    obs = logged.observation
    if isinstance(logged.answer, ErrorMessage):
        return ReplannedStep(
            step=obs.step,
            sim_time_s=obs.sim_time_s,
            new_plan=[tuple(p) for p in new_plan.tolist()],
            logged_plan=None,
            ade_m=None,
            fde_m=None,
            new_controls=_controls(new),
            logged_controls=None,
            action_identical=False,
            logged_error=logged.answer.code.value,
            safety=verdict,
        )
    old = logged.answer
    (ade, fde), *_ = displacement_errors(new_plan[None], _plan(old)[None])
    same = encode(new.model_copy(update={"planner_latency_ms": old.planner_latency_ms})) == logged.answer_bytes
    return ReplannedStep(
        step=obs.step,
        sim_time_s=obs.sim_time_s,
        new_plan=[tuple(p) for p in new_plan.tolist()],
        logged_plan=[tuple(p) for p in _plan(old).tolist()],
        ade_m=float(ade),
        fde_m=float(fde),
        new_controls=_controls(new),
        logged_controls=_controls(old),
        action_identical=same,
        safety=verdict,
        logged_safety=old.safety,
    )


def replan(
    episodes: list[LoggedEpisode],
    planner: Planner,
    spec: str,
    checkpoint: Path | None = None,
    safety: bool = False,
    runtime: object = None,
    on_step: StepHook | None = None,
) -> ReplanResult:
    """Re-plan every episode; the versions in each log's header are compared with this run's."""
    identity = planner_identity(planner, spec, checkpoint, safety, runtime)
    now = software_versions()
    differences: list[str] = []
    for episode in episodes:
        for line in version_differences(episode.header, now, identity):
            if line not in differences:
                differences.append(line)
    return ReplanResult(
        planner=planner.name,
        version_differences=differences,
        episodes=[replan_episode(e, planner, on_step) for e in episodes],
    )
