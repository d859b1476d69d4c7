"""A pool's batch on the server (protocol 1.4): its worlds' scenes straight from the columns, and the one reply.

The server decodes an ObservationBatch world by world (``unity_protocol.codec.decode_observation_batch``), plans
each world's step in the round's planning batch like any other step, and answers the pool once every world of the
batch has its action or its refusal (``BatchReply``). No object is made per agent: a world's scene takes its rows
of the columns, and its Observation (what the recorder and the wire log read) gets agents only when one of them runs.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.convert import agents_from_scene
from model.scene import AGENT_CLASSES, SceneFrame
from server.pipeline import StepResult
from unity_protocol.codec import DecodedBatch, encode
from unity_protocol.errors import ProtocolError, bounded
from unity_protocol.messages import (
    AGENT_LABEL_CODES,
    TRAJECTORY_STEPS,
    ActionBatch,
    BatchAction,
    BatchError,
    BatchObservation,
    Observation,
)
from unity_protocol.version import PROTOCOL_VERSION

_CLASS_OF_LABEL = np.array([AGENT_CLASSES.index(label.value) for label in AGENT_LABEL_CODES], dtype=np.int64)


def batch_scene(batch: DecodedBatch, slot: int, part: BatchObservation) -> SceneFrame:
    """World ``slot``'s scene, as ``bridge.convert.scene_from_observation`` makes it from an Observation (the same
    numbers; contiguous arrays, so that what reads them computes as it does on a per-world step)."""
    rows = batch.agent_rows[slot]
    boxes = batch.agent_boxes[rows]
    ego = part.ego
    return SceneFrame(
        ego_xy_m=np.array([ego.x_m, ego.y_m]),
        ego_yaw_rad=ego.yaw_rad,
        ego_extent_m=np.array([ego.length_m, ego.width_m]),
        ego_velocity_mps=np.array([ego.vx_mps, ego.vy_mps]),
        agents_xy_m=np.ascontiguousarray(boxes[:, 0:2]),
        agents_yaw_rad=np.ascontiguousarray(boxes[:, 2]),
        agents_extent_m=np.ascontiguousarray(boxes[:, 3:5]),
        agents_velocity_mps=np.ascontiguousarray(boxes[:, 5:7]),
        agents_class=_CLASS_OF_LABEL[batch.agent_labels[rows]],
        agents_track_id=batch.agent_track_ids[rows].astype(np.int64),
        sim_time_s=part.sim_time_s,
    )


def batch_observation(part: BatchObservation, scene: SceneFrame, with_agents: bool) -> Observation:
    """World ``part``'s step as an Observation, unvalidated (its fields were, by the batch's decoder); its agents
    made from the scene only ``with_agents`` (a recorder or a wire log reads them, the planning path does not)."""
    return Observation.model_construct(
        protocol_version=PROTOCOL_VERSION,
        kind="observation",
        world_id=part.world_id,
        episode_id=part.episode_id,
        step=part.step,
        sim_time_s=part.sim_time_s,
        ego=part.ego,
        agents=agents_from_scene(scene) if with_agents else [],
        environment=part.environment,
        raster=None,
        camera=None,
        collisions=part.collisions,
    )


@dataclass
class BatchReply:
    """The answer to one ObservationBatch, filled world by world; ``payload`` once every world has its entry."""

    query: Any  # the pool's zenoh.Query
    key: str
    pool_id: str
    size: int
    entries: dict[int, tuple[BatchAction, StepResult | None]] = field(default_factory=dict)

    def plan(self, slot: int, result: StepResult) -> None:
        obs = result.observation
        entry = BatchAction(
            world_id=obs.world_id,
            episode_id=obs.episode_id,
            step=obs.step,
            planner_latency_ms=result.latency_ms,
            safety=result.safety,
        )
        self.entries[slot] = (entry, result)

    def refuse(
        self, slot: int, world_id: str | None, episode_id: int | None, step: int | None, error: ProtocolError
    ) -> None:
        entry = BatchAction(
            world_id=bounded(world_id or "unknown", 256),
            episode_id=episode_id,
            step=step,
            error=BatchError(code=error.code, message=error.message, field=error.field),
        )
        self.entries[slot] = (entry, None)

    @property
    def complete(self) -> bool:
        return len(self.entries) == self.size

    def payload(self) -> bytes:
        """The ActionBatch's bytes: the entries in the batch's order, the planned worlds' rows stacked."""
        ordered = [self.entries[slot] for slot in range(self.size)]
        plans = [plan for _, plan in ordered if plan is not None]
        empty = np.zeros((0, TRAJECTORY_STEPS, 3))
        return encode(
            ActionBatch(
                pool_id=self.pool_id,
                worlds=[entry for entry, _ in ordered],
                trajectory_ego=np.stack([p.trajectory_ego for p in plans]) if plans else empty,
                trajectory_world=np.stack([p.trajectory_world for p in plans]) if plans else empty,
                controls=np.array(
                    [[p.controls.drive_force_n, p.controls.brake_force_n, p.controls.steering_rad] for p in plans]
                ).reshape(-1, 3),
            )
        )
