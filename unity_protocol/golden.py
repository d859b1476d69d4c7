"""Golden byte vectors: canonical messages whose encoded bytes are committed under ``golden/``.

The Python tests and the C# tests (``unity/Tests``) both check these files, so the two codecs
cannot drift apart. Values are chosen to have one obvious decimal spelling in every JSON writer.
The vectors are a 1.0.0 sender's bytes: every later 1.x receiver must read them unchanged.
Regenerate with ``bcssn-sim protocol golden`` only when the contract changes on purpose.
"""

import json
from pathlib import Path
from typing import Any

import numpy as np

from unity_protocol import messages
from unity_protocol.codec import encode, map_canonical_text, map_content_hash
from unity_protocol.errors import ErrorCode
from unity_protocol.messages import AgentLabel, CollisionType

GOLDEN_DIR = Path(__file__).parent / "golden"
BATCH_GOLDEN_DIR = GOLDEN_DIR / "batch"
"""The batch messages' vectors (a 1.4.0 sender's bytes): Python only, as the C# package sends no batches."""
BATCH_GOLDEN_VERSION = "1.4.0"


def _waypoints(scale: float) -> list[messages.Waypoint]:
    return [messages.Waypoint(x_m=scale * (i + 1), y_m=0.25 * i, yaw_rad=0.0625 * i) for i in range(12)]


def _at_rest(episode_id: int, step: int, sim_time_s: float, **payload: Any) -> messages.Observation:
    """unity-1's observation of an ego at rest at the origin, nothing around it, carrying ``payload``."""
    ego = messages.EgoState(x_m=0.0, y_m=0.0, yaw_rad=0.0, vx_mps=0.0, vy_mps=0.0)
    return messages.Observation(
        world_id="unity-1", episode_id=episode_id, step=step, sim_time_s=sim_time_s, ego=ego, **payload
    )


GOLDEN_VERSION = "1.0.0"


def golden_messages() -> dict[str, messages.Message]:
    """name -> message; the file ``golden/{name}.bin`` holds ``encode(message)``."""
    return {
        name: message.model_copy(update={"protocol_version": GOLDEN_VERSION}) for name, message in _messages().items()
    }


def _messages() -> dict[str, messages.Message]:
    raster = (np.arange(224 * 224 * 5, dtype=np.float32).reshape(224, 224, 5) % 4) / 4
    image = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    return {
        "hello": messages.WorldHello(world_id="unity-1", world_name="golden", mode="lockstep"),
        "server_info": messages.ServerInfo(
            server_id="srv",
            planner="expert",
            capabilities=["lockstep", "streaming"],
            max_message_bytes=8388608,
            worlds=2,
        ),
        "observation": messages.Observation(
            world_id="unity-1",
            episode_id=3,
            step=42,
            sim_time_s=4.25,
            ego=messages.EgoState(x_m=10.5, y_m=-2.25, yaw_rad=0.5, vx_mps=7.5, vy_mps=0.125, yaw_rate_radps=0.0625),
            agents=[
                messages.AgentBox(
                    track_id=7,
                    x_m=30.0,
                    y_m=3.5,
                    yaw_rad=-0.25,
                    length_m=4.5,
                    width_m=2.0,
                    vx_mps=6.0,
                    label=AgentLabel.TRUCK,
                ),
                messages.AgentBox(
                    track_id=9, x_m=12.0, y_m=8.0, yaw_rad=1.5, length_m=0.75, width_m=0.75, label=AgentLabel.PEDESTRIAN
                ),
            ],
            collisions=[messages.CollisionEvent(track_id=7, type=CollisionType.SIDE, sim_time_s=4.25)],
        ),
        "observation_raster": _at_rest(episode_id=3, step=43, sim_time_s=4.375, raster=raster),
        "observation_camera": _at_rest(
            episode_id=0,
            step=0,
            sim_time_s=0.0,
            camera=messages.CameraFrame(
                intrinsics=messages.CameraIntrinsics(
                    fx_px=800.0, fy_px=800.0, cx_px=320.0, cy_px=240.0, width_px=640, height_px=480
                ),
                pose=messages.CameraPose(
                    rotation=((0.0, 0.0, 1.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)), translation_m=(1.5, 0.0, 1.25)
                ),
                image=image,
                detections=[messages.PixelDetection(u_px=330.5, v_px=260.25, track_id=4)],
            ),
        ),
        "map": messages.MapMessage(
            world_id="unity-1",
            episode_id=3,
            route=["a"],
            lanes=[
                messages.Lane(
                    lane_id="a",
                    centerline=[(0.0, 0.0), (50.0, 0.0)],
                    left_boundary=[(0.0, 1.75), (50.0, 1.75)],
                    right_boundary=[(0.0, -1.75), (50.0, -1.75)],
                    successors=["b"],
                )
            ],
            crosswalks=[[(20.0, -2.0), (22.0, -2.0), (22.0, 2.0), (20.0, 2.0)]],
        ),
        "action": messages.Action(
            world_id="unity-1",
            episode_id=3,
            step=42,
            trajectory_ego=_waypoints(0.75),
            trajectory_world=_waypoints(1.5),
            controls=messages.Controls(drive_force_n=1200.5, brake_force_n=0.0, steering_rad=-0.03125),
            planner_latency_ms=3.5,
        ),
        "episode_end": messages.EpisodeEnd(
            world_id="unity-1",
            episode_id=3,
            scenario="cut_in",
            seed=11,
            steps=300,
            miles=0.25,
            collisions={CollisionType.FRONT: 1},
        ),
        "error": messages.ErrorMessage(
            world_id="unity-1", code=ErrorCode.NON_FINITE, message="ego.x_m is NaN", field="ego.x_m", step=42
        ),
    }


def batch_golden_messages() -> dict[str, messages.Message]:
    """name -> batch message; ``golden/batch/{name}.bin`` holds ``encode(message)``: two worlds, the first with
    two agents, and an answer planning the first and refusing the second."""
    ego = messages.EgoState(x_m=10.5, y_m=-2.25, yaw_rad=0.5, vx_mps=7.5, vy_mps=0.125)
    worlds = [
        messages.BatchObservation(world_id="pool-0", episode_id=3, step=42, sim_time_s=4.25, ego=ego, agent_count=2),
        messages.BatchObservation(world_id="pool-1", episode_id=0, step=0, sim_time_s=0.0, ego=ego),
    ]
    trajectory = np.array([[[0.75 * (i + 1), 0.25 * i, 0.0625 * i] for i in range(12)]])
    return {
        "observation_batch": messages.ObservationBatch(
            protocol_version=BATCH_GOLDEN_VERSION,
            pool_id="pool",
            worlds=worlds,
            agent_boxes=np.array([[30.0, 3.5, -0.25, 4.5, 2.0, 6.0, 0.0], [12.0, 8.0, 1.5, 0.75, 0.75, 0.0, 0.0]]),
            agent_track_ids=np.array([7, 9], dtype=np.int32),
            agent_labels=np.array([1, 3], dtype=np.uint8),
        ),
        "action_batch": messages.ActionBatch(
            protocol_version=BATCH_GOLDEN_VERSION,
            pool_id="pool",
            worlds=[
                messages.BatchAction(world_id="pool-0", episode_id=3, step=42, planner_latency_ms=3.5),
                messages.BatchAction(
                    world_id="pool-1",
                    episode_id=0,
                    step=0,
                    error=messages.BatchError(
                        code=ErrorCode.NO_MAP, message="no map for episode 0", field="episode_id"
                    ),
                ),
            ],
            trajectory_ego=trajectory,
            trajectory_world=2 * trajectory,
            controls=np.array([[1200.5, 0.0, -0.03125]]),
        ),
    }


MAP_HASH_VECTOR = "map_hash.json"
"""A map as a sender may write it (default fields left out), the canonical text its digest reads, and the digest."""


def map_hash_vector() -> dict[str, Any]:
    sent = {
        "lanes": [
            {
                "lane_id": "main",
                "centerline": [[0.0, 0.1], [1e-6, -0.0], [123456.789, 2.5e-7]],
                "left_boundary": [[0.0, 1.75], [100.0, 1.75]],
                "right_boundary": [[0.0, -1.75], [100.0, -1.75]],
            }
        ],
        "route": ["main"],
    }
    message = messages.MapMessage.model_validate({"world_id": "w", "episode_id": 0, **sent})
    return {"map": sent, "canonical_text": map_canonical_text(message), "map_hash": map_content_hash(message)}


def write_golden(directory: Path = GOLDEN_DIR) -> list[Path]:
    """Write every golden vector (the batch messages' under ``batch/``); returns the paths written."""
    paths = []
    for folder, vectors in ((directory, golden_messages()), (directory / "batch", batch_golden_messages())):
        folder.mkdir(parents=True, exist_ok=True)
        for name, message in vectors.items():
            path = folder / f"{name}.bin"
            path.write_bytes(encode(message))
            paths.append(path)
    vector = directory / MAP_HASH_VECTOR
    vector.write_text(json.dumps(map_hash_vector(), indent=2) + "\n")
    return [*paths, vector]
