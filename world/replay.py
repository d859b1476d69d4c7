"""Log replay: logged l5kit scenes as a world that talks to the server like any other (l5kit's closed-loop
protocol).

As l5kit's ``ClosedLoopSimulator`` with ``use_agents_gt``: the other agents follow the log
(non-reactive; the ones l5kit's label filter keeps), the ego starts at the scene's first logged frame
and is then moved by the plan, kinematically: its next pose is the plan's first waypoint (position and
yaw, 0.1 s ahead). The map is the dataset's (our recordings' own, or its semantic map; empty where
there is none). An episode is one scene, from its first frame to its last.

Every logged agent counts for the collisions, as in l5kit, not only those the label filter shows the planner;
the ego's box is the scene's ego extent (l5kit's car for Lyft data). What is measured per scene, and how a
scene fails, is ``model.evaluation.l5kit_closed_loop``.

An ego that the planner drives more than ``max_off_map_m`` from every lane of a non-empty map has left
the map: the episode ends there and says so (``left_map_at_step``); its metrics cover the steps driven.
"""

from dataclasses import dataclass, replace

import numpy as np

from bridge.convert import map_message_from_road_map, observation_from_scene
from model.data.l5kit_zarr import L5kitZarr
from model.evaluation.episodes import EpisodeMetrics
from model.evaluation.l5kit_closed_loop import ReplaySceneMetrics, scene_metrics
from model.scene import RoadMap, SceneFrame, wrap_angle
from unity_protocol.messages import MAX_SPEED_MPS, Action, CollisionEvent, CollisionType, MapMessage, Observation
from world.collisions import detect_collisions

DT_S = 0.1


class ReplayError(ValueError):
    """A replay that cannot start (no such scene, a scene too short to step)."""


def distance_to_segments(point: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> float:
    """Distance from a point (2,) to the nearest of many segments (S, 2) -> (S, 2), metres."""
    along = ends - starts
    t = np.clip(
        np.einsum("ij,ij->i", point - starts, along) / np.maximum(np.einsum("ij,ij->i", along, along), 1e-12), 0.0, 1.0
    )
    return float(np.min(np.linalg.norm(starts + t[:, None] * along - point, axis=1)))


@dataclass(frozen=True)
class _MapSegments:
    starts: np.ndarray  # (S, 2) every lane boundary segment, world frame
    ends: np.ndarray

    @staticmethod
    def of(road_map: RoadMap) -> "_MapSegments":
        boundaries = road_map.left_boundaries + road_map.right_boundaries
        lines = [np.asarray(b, dtype=np.float64).reshape(-1, 2) for b in boundaries]
        if not lines:
            return _MapSegments(np.zeros((0, 2)), np.zeros((0, 2)))
        return _MapSegments(np.concatenate([line[:-1] for line in lines]), np.concatenate([line[1:] for line in lines]))


class ReplayWorld:
    """``reset`` a scene, then alternate ``observation`` and ``apply`` until ``done`` (as ``MockWorld``)."""

    def __init__(self, dataset: L5kitZarr, max_off_map_m: float = 10.0) -> None:
        self.dataset = dataset
        self.max_off_map_m = max_off_map_m
        self.scene_index: int | None = None

    def reset(self, scene_index: int, episode_id: int) -> None:
        if not 0 <= scene_index < self.dataset.num_scenes:
            raise ReplayError(f"scene {scene_index} is not in {self.dataset.path} ({self.dataset.num_scenes} scenes)")
        frames = self.dataset.scene_frame_range(scene_index)
        if len(frames) < 2:
            raise ReplayError(f"scene {scene_index} has {len(frames)} frame: nothing to step")
        self.scene_index, self.episode_id, self.step = scene_index, episode_id, 0
        self.frames = frames
        self.road_map = self.dataset.road_map(scene_index)
        self._segments = _MapSegments.of(self.road_map)
        first = self.dataset.scene_frame(frames[0])
        self.ego_xy_m, self.ego_yaw_rad = np.asarray(first.ego_xy_m, dtype=np.float64), first.ego_yaw_rad
        self.ego_velocity_mps, self.ego_yaw_rate_radps = np.asarray(first.ego_velocity_mps, dtype=np.float64), 0.0
        self.ego_path_xy_m: list[np.ndarray] = [self.ego_xy_m]
        self.collided: dict[int, CollisionType] = {}
        self.collision_frames = {t: 0 for t in CollisionType}
        self.left_map_at_step: int | None = None
        self._observe_collisions()

    @property
    def done(self) -> bool:
        return self.step >= len(self.frames) - 1 or self.left_map_at_step is not None

    @property
    def _scene(self) -> int:
        """The scene being replayed (``reset`` sets it)."""
        if self.scene_index is None:
            raise ReplayError("no scene yet: reset() first")
        return self.scene_index

    @property
    def sim_time_s(self) -> float:
        return self.step * DT_S

    def map_message(self, world_id: str) -> MapMessage:
        return map_message_from_road_map(self.road_map, world_id, self.episode_id).model_copy(
            update={"scenario": self.scenario_name, "seed": self.scene_index}
        )

    @property
    def scenario_name(self) -> str:
        return f"l5kit-scene-{self.scene_index}"

    def scene(self) -> SceneFrame:
        """The logged agents of this step's frame around the simulated ego."""
        return replace(
            self.dataset.scene_frame(self.frames[self.step]),
            ego_xy_m=self.ego_xy_m,
            ego_yaw_rad=self.ego_yaw_rad,
            ego_velocity_mps=self.ego_velocity_mps,
            sim_time_s=self.sim_time_s,
        )

    def observation(self, world_id: str) -> Observation:
        return observation_from_scene(
            self.scene(),
            world_id,
            self.episode_id,
            self.step,
            self.new_collisions,
            yaw_rate_radps=self.ego_yaw_rate_radps,
        )

    def apply(self, action: Action) -> None:
        """The ego jumps to the plan's first waypoint (l5kit's kinematic update); the log moves on one frame."""
        first = action.trajectory_world[0]
        xy, yaw = np.array([first.x_m, first.y_m]), float(first.yaw_rad)
        velocity = (xy - self.ego_xy_m) / DT_S
        speed = float(np.hypot(*velocity))
        # the jump is l5kit's; the speed is only its estimate, kept within what an observation may carry
        self.ego_velocity_mps = velocity * min(1.0, MAX_SPEED_MPS / speed) if speed > 0 else velocity
        self.ego_yaw_rate_radps = float(wrap_angle(yaw - self.ego_yaw_rad)) / DT_S
        self.ego_xy_m, self.ego_yaw_rad = xy, yaw
        self.step += 1
        self.ego_path_xy_m.append(xy)
        self._observe_collisions()
        if len(self._segments.starts) and self.left_map_at_step is None:
            off = distance_to_segments(xy, self._segments.starts, self._segments.ends)
            if off > self.max_off_map_m:
                self.left_map_at_step = self.step

    def _observe_collisions(self) -> None:
        # Against every logged agent, as l5kit's collision metrics (the planner sees the filtered ones).
        agents = self.dataset.frame_agents(self.frames[self.step], label_threshold=None)
        extent = self.dataset.scene_ego_extent_m[self.scene_index]
        hits = detect_collisions(
            self.ego_xy_m,
            self.ego_yaw_rad,
            extent,
            agents["centroid"].astype(np.float64),
            agents["yaw"].astype(np.float64),
            agents["extent"][:, :2].astype(np.float64),
        )
        self.new_collisions = []
        if hits:  # l5kit's per-frame metric: the first agent found decides the frame's type
            self.collision_frames[hits[0][1]] += 1
        for index, kind in hits:
            track_id = int(agents["track_id"][index])
            if track_id not in self.collided:
                self.collided[track_id] = kind
                self.new_collisions.append(CollisionEvent(track_id=track_id, type=kind, sim_time_s=self.sim_time_s))

    @property
    def episode_metrics(self) -> EpisodeMetrics:
        """The mock world's per-episode record (collisions once per agent), for the common table."""
        return EpisodeMetrics.of_drive(
            self.scenario_name, self._scene, self.episode_id, self.step, self.ego_path_xy_m, self.collided
        )

    def scene_metrics(self) -> ReplaySceneMetrics:
        """l5kit's closed-loop metrics and validator outcomes of the steps simulated so far."""
        logged = self.dataset.ego_xy_m[list(self.frames)]
        return scene_metrics(
            self._scene, np.array(self.ego_path_xy_m), logged, self.collision_frames, self.left_map_at_step
        )


def parse_scenes(text: str, num_scenes: int) -> range:
    """``A:B`` (B exclusive, either may be left out) or ``A`` -> the scene indices, checked against the dataset."""
    try:
        if ":" in text:
            start_text, stop_text = text.split(":", 1)
            start, stop = int(start_text or 0), int(stop_text) if stop_text else num_scenes
        else:
            start = int(text)
            stop = start + 1
    except ValueError as error:
        raise ReplayError(f"--scenes wants A:B or A, got {text!r}") from error
    if not 0 <= start < stop <= num_scenes:
        raise ReplayError(f"--scenes {text}: the dataset has scenes 0..{num_scenes - 1}")
    return range(start, stop)


def replay_scenes(client, world: ReplayWorld, scenes: range, progress: bool = True) -> list[ReplaySceneMetrics]:
    """Each scene as one episode through ``client`` (a connected ``bridge.WorldClient``), in lockstep."""
    from tqdm import tqdm

    from unity_protocol.messages import EpisodeEnd
    from world.loop import run_episode

    results = []
    for episode_id, scene_index in enumerate(tqdm(scenes, unit="scene", disable=not progress)):
        world.reset(scene_index, episode_id)
        client.send_map(world.map_message(client.world_id))
        metrics = run_episode(world, client.world_id, client.step)
        client.end_episode(
            EpisodeEnd(
                world_id=client.world_id,
                episode_id=episode_id,
                scenario=world.scenario_name,
                seed=scene_index,
                steps=metrics.steps,
                miles=metrics.miles,
                collisions=metrics.collisions,
            )
        )
        scene = world.scene_metrics()
        if scene.left_map_at_step is not None:
            print(
                f"scene {scene_index}: the ego left the map at step {scene.left_map_at_step} (more than "
                f"{world.max_off_map_m:.0f} m from every lane); the episode ended there",
                flush=True,
            )
        results.append(scene)
    return results
