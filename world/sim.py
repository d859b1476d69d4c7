"""MockWorld: the headless world's state and its step (ego model, traffic, collisions), deterministic
per (scenario, seed).

After a collision the episode goes on and the boxes pass through each other: the count is what
the metric needs (once per agent per episode, as in l5kit's closed-loop evaluation), and stopping
the episode would hide what else the planner would have hit.
"""

from functools import lru_cache

import numpy as np

from bridge.convert import map_message_from_road_map, observation_from_scene
from model.evaluation.episodes import EpisodeMetrics
from model.polyline import pose_at
from model.scene import AGENT_CLASSES, RoadMap, SceneFrame
from unity_protocol.codec import map_content_hash
from unity_protocol.messages import Action, CollisionEvent, CollisionType, MapMessage, Observation, VehicleParams
from world.camera import CameraConfig, camera_frame
from world.collisions import detect_collisions
from world.ego import EgoModel, KinematicEgo, VehicleState, position_m, velocity_mps
from world.scenarios import Scenario, make_scenario, town
from world.traffic import Boxes, TrafficState, agent_boxes, initial_state, step_traffic

DT_S = 0.1
CAMERA_NOISE_STREAM = 0xCA3  # the camera's noise draws from its own stream of the episode's seed


@lru_cache(maxsize=16)
def route_map_message(route: tuple[str, ...]) -> MapMessage:
    """The town's map message for a route, built once (20 ms of pydantic for the 18 lanes, per episode of
    every world otherwise), with its content digest so that a server can be sent a reference to it instead;
    each episode copies it with its own ids."""
    template = map_message_from_road_map(town().road_map(route), world_id="template", episode_id=0)
    return template.model_copy(update={"map_hash": map_content_hash(template)})


@lru_cache(maxsize=16)
def route_road_map(route: tuple[str, ...]) -> RoadMap:
    """The town's map for a route, one object per route (the driving metrics keep their lane geometry per map)."""
    return town().road_map(route)


class MockWorld:
    """``reset`` an episode, then alternate ``observation`` and ``apply`` until ``done``."""

    def __init__(
        self,
        vehicle: VehicleParams | None = None,
        ego_model: EgoModel | None = None,
        camera: CameraConfig | None = None,
    ) -> None:
        """``camera``: also report the agents as a front camera's pixel detections in every observation."""
        self.vehicle = vehicle or VehicleParams()
        self.ego_model = ego_model or KinematicEgo(self.vehicle)
        self.camera = camera
        self.scenario: Scenario | None = None

    def reset(self, scenario: str, seed: int, episode_id: int) -> None:
        """Start an episode of ``scenario`` drawn from ``seed``; ``episode_id`` labels its messages."""
        self.scenario = make_scenario(scenario, seed)
        self.episode_id = episode_id
        self.step = 0
        (xy,), (yaw,) = pose_at(self.scenario.ego_path, np.array([self.scenario.ego_s0_m]))
        self.ego = VehicleState(
            x_m=float(xy[0]), y_m=float(xy[1]), yaw_rad=float(yaw), speed_mps=self.scenario.ego_speed0_mps
        )
        self.traffic: TrafficState = initial_state(self.scenario.agents)
        specs = self.scenario.agents
        self.agents_class = np.array([AGENT_CLASSES.index(s.label) for s in specs], dtype=np.int64)
        self.agents_track_id = np.array([s.track_id for s in specs], dtype=np.int64)
        self.agents_class.flags.writeable = self.agents_track_id.flags.writeable = False  # every scene shares them
        self.boxes = agent_boxes(self.scenario.agent_table, self.traffic, self.sim_time_s)
        self.camera_rng = np.random.default_rng([seed, CAMERA_NOISE_STREAM])
        self.ego_path_xy_m: list[np.ndarray] = [position_m(self.ego)]
        self.collided: dict[int, CollisionType] = {}
        self.counted = np.zeros(len(specs), dtype=bool)  # per agent: in ``collided`` already
        self.new_collisions: list[CollisionEvent] = []
        self._detect_collisions()

    @property
    def sim_time_s(self) -> float:
        return self.step * DT_S

    @property
    def done(self) -> bool:
        return self.sim_time_s >= self._require_scenario().duration_s - 1e-9

    @property
    def ego_extent_m(self) -> np.ndarray:
        """(2,) length, width of the ego's box."""
        return np.array([self.vehicle.length_m, self.vehicle.width_m])

    @property
    def road_map(self) -> RoadMap:
        return route_road_map(self._require_scenario().route)

    def map_message(self, world_id: str) -> MapMessage:
        scenario = self._require_scenario()
        return route_map_message(scenario.route).model_copy(
            update={
                "world_id": world_id,
                "episode_id": self.episode_id,
                "scenario": scenario.name,
                "seed": scenario.seed,
            }
        )

    def scene(self) -> SceneFrame:
        """What the planner may know now: the ego and the agents, world frame."""
        boxes = self.boxes
        return SceneFrame(
            ego_xy_m=position_m(self.ego),
            ego_yaw_rad=self.ego.yaw_rad,
            ego_extent_m=self.ego_extent_m,
            ego_velocity_mps=velocity_mps(self.ego),
            agents_xy_m=boxes.xy_m,
            agents_yaw_rad=boxes.yaw_rad,
            agents_extent_m=boxes.extent_m,
            agents_velocity_mps=boxes.velocity_mps,
            agents_class=self.agents_class,
            agents_track_id=self.agents_track_id,
            sim_time_s=self.sim_time_s,
        )

    def observation(self, world_id: str) -> Observation:
        scene = self.scene()
        return observation_from_scene(
            scene,
            world_id,
            self.episode_id,
            self.step,
            self.new_collisions,
            yaw_rate_radps=self.ego.yaw_rate_radps,
            steering_rad=self.ego.steering_rad,
            environment=self._require_scenario().environment,
            camera=None if self.camera is None else camera_frame(self.camera, scene, self.camera_rng),
        )

    def apply(self, action: Action) -> None:
        """Advance one step: the ego follows ``action``, traffic reacts to where the ego was, collisions are checked."""
        scenario = self._require_scenario()
        ego_box = Boxes(
            position_m(self.ego)[None],
            np.array([self.ego.yaw_rad]),
            self.ego_extent_m[None],
            velocity_mps(self.ego)[None],
        )
        self.traffic = step_traffic(scenario.agent_table, self.traffic, ego_box, self.sim_time_s, DT_S, self.boxes)
        self.ego = self.ego_model.step(self.ego, action, scenario.environment, DT_S)
        self.step += 1
        self.boxes = agent_boxes(scenario.agent_table, self.traffic, self.sim_time_s)
        self.ego_path_xy_m.append(position_m(self.ego))
        self._detect_collisions()

    def set_ego(self, ego: VehicleState) -> None:
        """Put the ego somewhere else (the recorder's perturbations); its path, and so the miles, follow it."""
        self.ego = ego
        self.ego_path_xy_m[-1] = position_m(ego)

    @property
    def episode_metrics(self) -> EpisodeMetrics:
        scenario = self._require_scenario()
        return EpisodeMetrics.of_drive(
            scenario.name, scenario.seed, self.episode_id, self.step, self.ego_path_xy_m, self.collided
        )

    def _detect_collisions(self) -> None:
        boxes, specs = self.boxes, self._require_scenario().agents
        self.new_collisions = []
        hits = detect_collisions(
            position_m(self.ego),
            self.ego.yaw_rad,
            self.ego_extent_m,
            boxes.xy_m,
            boxes.yaw_rad,
            boxes.extent_m,
            skip=self.counted,
        )
        for index, kind in hits:
            track_id = specs[index].track_id
            self.counted[index] = True
            if track_id not in self.collided:
                self.collided[track_id] = kind
                self.new_collisions.append(CollisionEvent(track_id=track_id, type=kind, sim_time_s=self.sim_time_s))

    def _require_scenario(self) -> Scenario:
        if self.scenario is None:
            raise RuntimeError("MockWorld.reset(scenario, seed, episode_id) first")
        return self.scenario
