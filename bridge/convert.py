"""Wire messages <-> the planner's numpy scene types (model.scene). Both sides of the wire use these."""

import numpy as np

from model.scene import AGENT_CLASSES, RoadMap, SceneFrame, ego_to_world
from unity_protocol.messages import (
    AgentBox,
    AgentLabel,
    CameraFrame,
    CollisionEvent,
    EgoState,
    Environment,
    Lane,
    MapMessage,
    Observation,
    Waypoint,
)

_CLASS_INDEX = {name: i for i, name in enumerate(AGENT_CLASSES)}


def scene_from_observation(obs: Observation, agents: list[AgentBox] | None = None) -> SceneFrame:
    """The scene of an observation; ``agents`` overrides ``obs.agents`` (e.g. agents recovered from a camera)."""
    boxes = obs.agents if agents is None else agents
    ego = obs.ego
    return SceneFrame(
        ego_xy_m=np.array([ego.x_m, ego.y_m]),
        ego_yaw_rad=ego.yaw_rad,
        ego_extent_m=np.array([ego.length_m, ego.width_m]),
        ego_velocity_mps=np.array([ego.vx_mps, ego.vy_mps]),
        agents_xy_m=np.array([[a.x_m, a.y_m] for a in boxes]).reshape(-1, 2),
        agents_yaw_rad=np.array([a.yaw_rad for a in boxes], dtype=np.float64),
        agents_extent_m=np.array([[a.length_m, a.width_m] for a in boxes]).reshape(-1, 2),
        agents_velocity_mps=np.array([[a.vx_mps, a.vy_mps] for a in boxes]).reshape(-1, 2),
        agents_class=np.array([_CLASS_INDEX[a.label.value] for a in boxes], dtype=np.int64),
        agents_track_id=np.array([a.track_id for a in boxes], dtype=np.int64),
        sim_time_s=obs.sim_time_s,
    )


def agents_from_scene(scene: SceneFrame) -> list[AgentBox]:
    """The scene's agents as wire boxes."""
    return [
        AgentBox(
            track_id=int(tid),
            x_m=float(xy[0]),
            y_m=float(xy[1]),
            yaw_rad=float(yaw),
            length_m=float(ext[0]),
            width_m=float(ext[1]),
            vx_mps=float(v[0]),
            vy_mps=float(v[1]),
            label=AgentLabel(AGENT_CLASSES[int(cls)]),
        )
        for tid, xy, yaw, ext, v, cls in zip(
            scene.agents_track_id,
            scene.agents_xy_m,
            scene.agents_yaw_rad,
            scene.agents_extent_m,
            scene.agents_velocity_mps,
            scene.agents_class,
            strict=True,
        )
    ]


def ego_state_from_scene(scene: SceneFrame, yaw_rate_radps: float = 0.0, steering_rad: float = 0.0) -> EgoState:
    return EgoState(
        x_m=float(scene.ego_xy_m[0]),
        y_m=float(scene.ego_xy_m[1]),
        yaw_rad=float(scene.ego_yaw_rad),
        vx_mps=float(scene.ego_velocity_mps[0]),
        vy_mps=float(scene.ego_velocity_mps[1]),
        yaw_rate_radps=yaw_rate_radps,
        steering_rad=steering_rad,
        length_m=float(scene.ego_extent_m[0]),
        width_m=float(scene.ego_extent_m[1]),
    )


def observation_from_scene(
    scene: SceneFrame,
    world_id: str,
    episode_id: int,
    step: int,
    collisions: list[CollisionEvent],
    yaw_rate_radps: float = 0.0,
    steering_rad: float = 0.0,
    environment: Environment | None = None,
    camera: CameraFrame | None = None,
) -> Observation:
    """A world's observation of ``scene`` at ``scene.sim_time_s``: its ego and agents as wire messages."""
    return Observation(
        world_id=world_id,
        episode_id=episode_id,
        step=step,
        sim_time_s=scene.sim_time_s,
        ego=ego_state_from_scene(scene, yaw_rate_radps=yaw_rate_radps, steering_rad=steering_rad),
        agents=agents_from_scene(scene),
        environment=Environment() if environment is None else environment,
        camera=camera,
        collisions=collisions,
    )


def road_map_from_message(msg: MapMessage) -> RoadMap:
    def poly(points: list) -> np.ndarray:
        return np.asarray(points, dtype=np.float64).reshape(-1, 2)

    return RoadMap(
        lane_ids=tuple(lane.lane_id for lane in msg.lanes),
        centerlines=tuple(poly(lane.centerline) for lane in msg.lanes),
        left_boundaries=tuple(poly(lane.left_boundary) for lane in msg.lanes),
        right_boundaries=tuple(poly(lane.right_boundary) for lane in msg.lanes),
        successors=tuple(tuple(lane.successors) for lane in msg.lanes),
        speed_limits_mps=tuple(lane.speed_limit_mps for lane in msg.lanes),
        crosswalks=tuple(poly(c) for c in msg.crosswalks),
        route=tuple(msg.route),
    )


def map_message_from_road_map(road_map: RoadMap, world_id: str, episode_id: int) -> MapMessage:
    def points(array: np.ndarray) -> list[tuple[float, float]]:
        return [(float(x), float(y)) for x, y in np.asarray(array)]

    lanes = [
        Lane(
            lane_id=lane_id,
            centerline=points(c),
            left_boundary=points(lb),
            right_boundary=points(rb),
            successors=list(succ),
            speed_limit_mps=limit,
        )
        for lane_id, c, lb, rb, succ, limit in zip(
            road_map.lane_ids,
            road_map.centerlines,
            road_map.left_boundaries,
            road_map.right_boundaries,
            road_map.successors,
            road_map.speed_limits_mps,
            strict=True,
        )
    ]
    return MapMessage(
        world_id=world_id,
        episode_id=episode_id,
        lanes=lanes,
        crosswalks=[points(c) for c in road_map.crosswalks],
        route=list(road_map.route),
    )


def waypoints(trajectory: np.ndarray) -> list[Waypoint]:
    """(12, 3) x_m, y_m, yaw_rad -> wire waypoints."""
    return [Waypoint(x_m=float(x), y_m=float(y), yaw_rad=float(yaw)) for x, y, yaw in np.asarray(trajectory)]


def trajectory_array(points: list[Waypoint]) -> np.ndarray:
    """Wire waypoints -> (12, 3) array."""
    return np.array([[p.x_m, p.y_m, p.yaw_rad] for p in points], dtype=np.float64)


def trajectory_to_world(trajectory_ego: np.ndarray, ego_xy: np.ndarray, ego_yaw: float) -> np.ndarray:
    """(12, 3) ego-frame trajectory -> world frame (positions rotated and shifted, yaws offset)."""
    xy = ego_to_world(trajectory_ego[:, :2], ego_xy, ego_yaw)
    return np.concatenate([xy, (trajectory_ego[:, 2:3] + ego_yaw)], axis=1)
