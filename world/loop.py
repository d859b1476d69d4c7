"""The world's side of the closed loop, independent of who plans: observe, ask for an action, apply.

``run_episode`` is shared by the product path (``bcssn_sim.run.worlds``, where ``act`` is
``WorldClient.step``) and by the in-process loop of tests and tools (``act_locally``: the planner
called directly, no Zenoh). The local Action is built as the server builds it (the trajectory in
both frames); its controls are zero because the kinematic ego follows the trajectory.
"""

import time
from collections.abc import Callable, Sequence
from typing import Generic, Protocol, TypeVar

import numpy as np

from bridge.convert import road_map_from_message, scene_from_observation, trajectory_to_world, waypoints
from model.evaluation.driving import TraceRecorder, driving_terms
from model.evaluation.episodes import EpisodeMetrics
from model.planners.base import Planner, planning_input
from model.scene import RoadMap
from unity_protocol.messages import Action, Controls, Observation, VehicleParams
from world.sim import MockWorld

LOCAL_WORLD_ID = "local"

Act = Callable[[Observation], Action]


class SteppedWorld(Protocol):
    """What ``run_episode`` needs of a world (the mock world and the log-replay world are both one)."""

    @property
    def done(self) -> bool: ...

    def observation(self, world_id: str) -> Observation: ...

    def apply(self, action: Action) -> None: ...

    @property
    def episode_metrics(self) -> EpisodeMetrics: ...

    @property
    def road_map(self) -> RoadMap:
        """The episode's map (lanes, their limits and the ego's route): what the driving metrics read."""
        ...


W = TypeVar("W", bound=SteppedWorld)
W_contra = TypeVar("W_contra", bound=SteppedWorld, contravariant=True)


class EpisodeHooks(Protocol[W_contra]):
    """Called by ``run_episode`` (the recorder is one): once the world is reset, after every applied action
    (it may move the ego), and when the episode is done."""

    def start(self, world: W_contra) -> None: ...

    def after_step(self, world: W_contra) -> None: ...

    def finish(self, world: W_contra) -> None: ...


def run_episode(world: W, world_id: str, act: Act, hooks: EpisodeHooks[W] | None = None) -> EpisodeMetrics:
    """Step a reset world until done; the metrics carry each ``act`` round trip in ms, how many plans the
    server's safety layer replaced, and the driving terms (``model.evaluation.driving``) of the observations it
    sent, with one more observation of where the last action left the ego."""
    episode = EpisodeSteps(world, world_id, hooks)
    while not world.done:
        observation = episode.observe()
        start = time.perf_counter()
        action = act(observation)
        episode.acted(action, 1000.0 * (time.perf_counter() - start))
        world.apply(action)
        episode.applied()
    return episode.finish()


class EpisodeSteps(Generic[W]):
    """``run_episode``'s bookkeeping one step at a time, for a caller that steps several worlds together (a pool):
    ``observe``, ask for the action, ``acted``, apply it, ``applied``; ``finish`` once the world is done."""

    def __init__(self, world: W, world_id: str, hooks: EpisodeHooks[W] | None = None) -> None:
        self.world, self.world_id, self.hooks = world, world_id, hooks
        self.latencies_ms: list[float] = []
        self.interventions = 0
        self.trace = TraceRecorder()
        if hooks is not None:
            hooks.start(world)

    def observe(self) -> Observation:
        observation = self.world.observation(self.world_id)
        self.trace.add(observation)
        return observation

    def observed_rows(self, observation: Observation, agent_rows: np.ndarray, labels: Sequence[str]) -> Observation:
        """``observation`` is the world's now, its agents given as rows instead of objects (a world pool makes its
        worlds' observations from its arrays: ``TraceRecorder.add_rows``)."""
        self.trace.add_rows(observation, agent_rows, labels)
        return observation

    def acted(self, action: Action, latency_ms: float) -> None:
        """``action`` answered the latest observation after ``latency_ms``."""
        self.latencies_ms.append(latency_ms)
        self.interventions += action.safety is not None and action.safety.action == "replaced"

    def applied(self) -> None:
        if self.hooks is not None:
            self.hooks.after_step(self.world)

    def finish(self) -> EpisodeMetrics:
        if self.hooks is not None:
            self.hooks.finish(self.world)
        self.trace.add(self.world.observation(self.world_id))
        return self.world.episode_metrics.model_copy(
            update={
                "step_latency_ms": self.latencies_ms,
                "interventions": self.interventions,
                "driving": driving_terms(self.trace.trace(self.world.road_map)),
            }
        )


def plan_action(
    planner: Planner, observation: Observation, road_map: RoadMap, vehicle: VehicleParams | None = None
) -> Action:
    """The planner's Action for one observation (a batch of one) of a world driving ``vehicle``."""
    scene = scene_from_observation(observation)
    start = time.perf_counter()
    (plan,) = planner.plan([planning_input(planner, scene, road_map, vehicle=vehicle)])
    latency_ms = 1000.0 * (time.perf_counter() - start)
    return Action(
        world_id=observation.world_id,
        episode_id=observation.episode_id,
        step=observation.step,
        trajectory_ego=waypoints(plan),
        trajectory_world=waypoints(trajectory_to_world(plan, scene.ego_xy_m, scene.ego_yaw_rad)),
        controls=Controls(drive_force_n=0.0, brake_force_n=0.0, steering_rad=0.0),
        planner_latency_ms=latency_ms,
    )


def run_local_episode(
    world: MockWorld,
    planner: Planner,
    scenario: str,
    seed: int,
    episode_id: int = 0,
    hooks: EpisodeHooks[MockWorld] | None = None,
) -> EpisodeMetrics:
    """One episode with ``planner`` in this process; the map goes through the wire conversion as on the server."""
    world.reset(scenario, seed, episode_id)
    road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))
    return run_episode(
        world, LOCAL_WORLD_ID, lambda observation: plan_action(planner, observation, road_map, world.vehicle), hooks
    )
