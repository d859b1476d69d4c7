"""PoolClient: the steps of a pool's K worlds as one ObservationBatch query per server (protocol 1.4).

Each world keeps its own WorldClient (its hello naming the pool, its liveliness token, its maps and episode ends,
its reconnection). A step of the pool goes as one batch to each server its worlds are served by, when that server
lists the ``pool-batch`` capability; a world whose server does not, or whose batch went unanswered, or whose part
came back ``unknown_world`` / ``no_map`` (a restarted server), steps alone through its WorldClient, which finds a
server again, says hello, resends the map and retries: the next step batches again.
"""

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bridge.client import WorldClient
from unity_protocol import keys
from unity_protocol.codec import decode_batch_reply, encode
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import (
    AGENT_LABEL_CODES,
    POOL_BATCH_CAPABILITY,
    TRAJECTORY_DT_S,
    Action,
    ActionBatch,
    BatchAction,
    BatchObservation,
    ErrorMessage,
    Observation,
    ObservationBatch,
    ServerInfo,
)

log = logging.getLogger(__name__)

Answer = Action | ProtocolError
RECOVERED_ALONE = (ErrorCode.UNKNOWN_WORLD, ErrorCode.NO_MAP)
"""A world refused with these in a batch steps alone: its WorldClient re-announces it and resends its map."""
_LABEL_CODE = {label: code for code, label in enumerate(AGENT_LABEL_CODES)}


CONNECTS_AT_ONCE = 8
"""Handshakes a pool runs at once: each asks every server's info first, and a server keeps at most 16 waiting
messages of its shared info keys (world_pending), refusing the rest rate_limited: 64 at once lost most of theirs."""


def connect_all(clients: list[WorldClient]) -> list[ServerInfo | Exception]:
    """Connect every client, ``CONNECTS_AT_ONCE`` at a time (each handshake waits for the servers' answers); each
    one's ServerInfo, or the exception that stopped it."""
    results: list[ServerInfo | Exception] = [RuntimeError("not connected")] * len(clients)

    def connect(index: int) -> None:
        try:
            results[index] = clients[index].connect()
        except Exception as exc:  # this world cannot start; the caller decides what the others do
            results[index] = exc

    for first in range(0, len(clients), CONNECTS_AT_ONCE):
        wave = [
            threading.Thread(target=connect, args=(i,))
            for i in range(first, min(first + CONNECTS_AT_ONCE, len(clients)))
        ]
        for thread in wave:
            thread.start()
        for thread in wave:
            thread.join()
    return results


class PoolClient:
    """The pool ``pool_id`` of ``clients`` (connected WorldClients whose hellos name ``pool_id``)."""

    def __init__(self, pool_id: str, clients: list[WorldClient], query_timeout_s: float = 5.0) -> None:
        keys.validate_world_id(pool_id)
        self.pool_id = pool_id
        self.clients = clients
        self.query_timeout_s = query_timeout_s
        self.batches = 0  # batch queries answered with an ActionBatch
        self.alone = 0  # world steps that went alone
        self._last_report_s = 0.0

    def step(self, observations: dict[int, Observation]) -> dict[int, Answer]:
        """The answer to each world's observation (keys: indices into ``clients``): an Action, or the ProtocolError
        that refused it. ServerUnavailable (from a world stepping alone) is raised."""
        return self.step_with(
            list(observations),
            lambda indices: observation_batch(self.pool_id, [observations[i] for i in indices]),
            observations.__getitem__,
        )

    def step_with(
        self,
        indices: list[int],
        batch: Callable[[list[int]], ObservationBatch],
        observation: Callable[[int], Observation],
    ) -> dict[int, Answer]:
        """``step`` for a caller that makes the batch itself (``batch(indices)``: the step of those worlds, in that
        order) and a world's Observation only when it steps alone (``observation(index)``)."""
        by_server: dict[str, list[int]] = {}
        for index in indices:
            server = _batch_server(self.clients[index])
            if server is not None:
                by_server.setdefault(server, []).append(index)
        answers: dict[int, Answer] = {}
        for server_id, grouped in by_server.items():
            answers.update(self._batch(server_id, grouped, batch(grouped)))
        for index in indices:
            if index not in answers:
                answers[index] = self._alone(self.clients[index], observation(index))
        return answers

    def _batch(self, server_id: str, indices: list[int], message: ObservationBatch) -> dict[int, Answer]:
        """The worlds' answers from one batch to ``server_id``; those to retry alone are left out."""
        client = self.clients[indices[0]]
        reply = client.query(keys.batch(self.pool_id, server_id), encode(message), self.query_timeout_s)
        if reply is None:
            return {}
        try:
            answer = decode_batch_reply(reply)
        except ProtocolError as exc:
            self._report(f"undecodable batch reply from {server_id}: {exc}; the worlds step alone")
            return {}
        if isinstance(answer, ErrorMessage) or len(answer.worlds) != len(indices):
            self._report(f"server {server_id} refused the batch ({_what(answer)}); the worlds step alone")
            return {}
        self.batches += 1
        return {
            index: action
            for index, action in zip(indices, actions_of(answer), strict=True)
            if not (isinstance(action, ProtocolError) and action.code in RECOVERED_ALONE)
        }

    def _alone(self, client: WorldClient, observation: Observation) -> Answer:
        self.alone += 1
        try:
            return client.step(observation)
        except ProtocolError as exc:
            return exc

    def _report(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_report_s >= 1.0:
            self._last_report_s = now
            log.warning("pool %s: %s", self.pool_id, text)


def _batch_server(client: WorldClient) -> str | None:
    """The server a world's step may be batched to: its own, when it takes batches and the world is in a pool."""
    info = client.server_info
    if client.hello.pool_id is None or client.server_id is None or info is None or client.server_lost:
        return None
    return client.server_id if POOL_BATCH_CAPABILITY in info.capabilities else None


def _what(answer: ActionBatch | ErrorMessage) -> str:
    if isinstance(answer, ErrorMessage):
        return f"{answer.code.value}: {answer.message}"
    return f"{len(answer.worlds)} answers for another number of worlds"


@dataclass(frozen=True)
class AgentColumns:
    """The agents of a batch's worlds as its columns (ObservationBatch's ``agent_*``) and each world's count."""

    boxes: np.ndarray  # (N, 7) float64, AGENT_COLUMNS
    track_ids: np.ndarray  # (N,) int32
    labels: np.ndarray  # (N,) uint8, indices into AGENT_LABEL_CODES
    counts: list[int]


def observation_batch(
    pool_id: str, observations: list[Observation], columns: AgentColumns | None = None
) -> ObservationBatch:
    """The pool's step: each observation's small fields, and all their agents as columns (rows in order), taken
    from ``columns`` when given (``observations[i].agents`` is then not read) or else from the observations."""
    columns = columns or agent_columns(observations)
    parts = [
        BatchObservation(
            world_id=obs.world_id,
            episode_id=obs.episode_id,
            step=obs.step,
            sim_time_s=obs.sim_time_s,
            ego=obs.ego,
            environment=obs.environment,
            collisions=obs.collisions,
            agent_count=count,
        )
        for obs, count in zip(observations, columns.counts, strict=True)
    ]
    return ObservationBatch(
        pool_id=pool_id,
        worlds=parts,
        agent_boxes=columns.boxes,
        agent_track_ids=columns.track_ids,
        agent_labels=columns.labels,
    )


def agent_columns(observations: list[Observation]) -> AgentColumns:
    """The observations' agents as a batch's columns."""
    agents = [agent for obs in observations for agent in obs.agents]
    return AgentColumns(
        boxes=np.array(
            [(a.x_m, a.y_m, a.yaw_rad, a.length_m, a.width_m, a.vx_mps, a.vy_mps) for a in agents], dtype=np.float64
        ).reshape(-1, 7),
        track_ids=np.array([a.track_id for a in agents], dtype=np.int32),
        labels=np.array([_LABEL_CODE[a.label] for a in agents], dtype=np.uint8),
        counts=[len(obs.agents) for obs in observations],
    )


def actions_of(batch: ActionBatch) -> list[Answer]:
    """Each world's Action (built from its rows, unvalidated: the batch was) or the ProtocolError refusing it."""
    answers: list[Answer] = []
    row = 0
    for entry in batch.worlds:
        if entry.error is not None:
            answers.append(ProtocolError(entry.error.code, entry.error.message, entry.error.field))
            continue
        answers.append(_action(entry, batch, row))
        row += 1
    return answers


def _action(entry: BatchAction, batch: ActionBatch, row: int) -> Action:
    """World ``entry``'s Action from its rows: one validation of the whole message (pydantic's core makes its 24
    waypoints faster than Python makes them unvalidated, model_construct)."""
    drive, brake, steering = batch.controls[row].tolist()
    return Action.model_validate(
        {
            "protocol_version": batch.protocol_version,
            "world_id": entry.world_id,
            "episode_id": entry.episode_id,
            "step": entry.step,
            "dt_s": TRAJECTORY_DT_S,
            "trajectory_ego": _waypoints(batch.trajectory_ego[row]),
            "trajectory_world": _waypoints(batch.trajectory_world[row]),
            "controls": {"drive_force_n": drive, "brake_force_n": brake, "steering_rad": steering},
            "planner_latency_ms": entry.planner_latency_ms,
            "safety": entry.safety,
        }
    )


def _waypoints(rows: np.ndarray) -> list[dict[str, float]]:
    return [{"x_m": x, "y_m": y, "yaw_rad": yaw} for x, y, yaw in rows.tolist()]
