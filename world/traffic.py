"""Traffic: agents that follow paths along lanes with the intelligent driver model (IDM, Treiber
et al. 2000), against the nearest vehicle ahead on their path (the ego included).

Pure functions over typed state: ``TrafficState`` is replaced, never mutated. Each agent drives at
arc length ``s`` along its own ``Path`` with a lateral offset ``d`` (non-zero during a scripted
lane change). Scripted behaviour a scenario needs (hard braking, cutting in, a distracted driver)
is data on the agent (``AgentSpec``), not code in the scenario.
"""

from dataclasses import dataclass, replace

import numpy as np

from model.driver_model import DriverArrays, DriverParams, box_half_extents, idm_acceleration
from model.polyline import Path, PathBundle

# How far two paths' users may be apart sideways, beyond touching, and still count as in one lane.
LANE_MATCH_MARGIN_M = 0.3
# Vehicles farther apart than this are never each other's leader (saves projecting them).
LEADER_SEARCH_RADIUS_M = 150.0
_EPS = 1e-6


@dataclass(frozen=True)
class HardBrake:
    """Brake at ``decel_mps2`` from ``at_s`` (sim time) to a stop, stay stopped ``hold_s``, then resume IDM."""

    at_s: float
    decel_mps2: float
    hold_s: float


@dataclass(frozen=True)
class LaneChange:
    """Move ``offset_m`` sideways (left +) over ``duration_s`` once the agent is ``trigger_ahead_m``
    ahead of the ego along its path (centre to centre; negative: behind). Ignores whoever is there."""

    offset_m: float
    duration_s: float
    trigger_ahead_m: float


@dataclass(frozen=True)
class AgentSpec:
    track_id: int
    path: Path
    s0_m: float
    speed0_mps: float
    driver: DriverParams
    length_m: float = 4.5
    width_m: float = 1.9
    label: str = "car"  # one of model.scene.AGENT_CLASSES
    hard_brake: HardBrake | None = None
    lane_change: LaneChange | None = None


@dataclass(frozen=True)
class TrafficState:
    """Per-agent arrays (N,): arc length m, speed m/s, lateral offset m, and event times (s, NaN = not yet)."""

    s_m: np.ndarray
    speed_mps: np.ndarray
    d_m: np.ndarray
    lane_change_start_s: np.ndarray
    noticed_at_s: np.ndarray
    stopped_at_s: np.ndarray


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes with velocities, world frame: xy (N, 2) m, yaw (N,) rad, extent (N, 2) length/width m,
    velocity (N, 2) m/s."""

    xy_m: np.ndarray
    yaw_rad: np.ndarray
    extent_m: np.ndarray
    velocity_mps: np.ndarray


def initial_state(specs: tuple[AgentSpec, ...]) -> TrafficState:
    n = len(specs)
    attentive = np.array([spec.driver.attention_ttc_s == float("inf") for spec in specs], dtype=bool)
    return TrafficState(
        s_m=np.array([spec.s0_m for spec in specs], dtype=np.float64),
        speed_mps=np.array([spec.speed0_mps for spec in specs], dtype=np.float64),
        d_m=np.zeros(n),
        lane_change_start_s=np.full(n, np.nan),
        noticed_at_s=np.where(attentive, -np.inf, np.nan),
        stopped_at_s=np.full(n, np.nan),
    )


@dataclass(frozen=True)
class AgentTable:
    """The agents' specs and what ``step_traffic`` needs of them as (N,) arrays. Built once per scenario, which
    owns it (``Scenario.agent_table``), so every step of an episode uses the same arrays."""

    specs: tuple[AgentSpec, ...]
    paths: PathBundle  # the distinct paths
    path_index: np.ndarray  # (N,) index into paths
    half_length_m: np.ndarray  # (N,) half of each agent's length
    half_width_m: np.ndarray
    extent_m: np.ndarray  # (N, 2)
    box_path: np.ndarray  # (P * (N + 1),) the path of each row of ``paths.project`` of the N + 1 boxes, flattened
    others: np.ndarray  # (N, N + 1) bool: box j is not agent i itself
    row_start: np.ndarray  # (N,) i * (N + 1): where row i of an (N, N + 1) array starts, flattened
    drivers: DriverArrays
    brake_at_s: np.ndarray  # NaN: no hard brake
    brake_decel_mps2: np.ndarray
    brake_hold_s: np.ndarray
    change_offset_m: np.ndarray  # 0 and NaN trigger: no lane change
    change_duration_s: np.ndarray
    change_trigger_ahead_m: np.ndarray

    @classmethod
    def of(cls, specs: tuple[AgentSpec, ...]) -> "AgentTable":
        paths: list[Path] = []
        index: list[int] = []
        for spec in specs:
            if not any(spec.path is p for p in paths):
                paths.append(spec.path)
            index.append(next(k for k, p in enumerate(paths) if p is spec.path))
        nan = float("nan")
        brake = [(b.at_s, b.decel_mps2, b.hold_s) if (b := s.hard_brake) else (nan, 0.0, 0.0) for s in specs]
        change = [
            (c.offset_m, c.duration_s, c.trigger_ahead_m) if (c := s.lane_change) else (0.0, 1.0, nan) for s in specs
        ]
        columns = (
            np.array(brake, dtype=np.float64).reshape(-1, 3).T,
            np.array(change, dtype=np.float64).reshape(-1, 3).T,
        )
        return cls(
            specs=specs,
            paths=PathBundle.of(tuple(paths)),
            path_index=np.array(index, dtype=np.int64),
            half_length_m=0.5 * np.array([s.length_m for s in specs], dtype=np.float64),
            half_width_m=0.5 * np.array([s.width_m for s in specs], dtype=np.float64),
            extent_m=np.array([[s.length_m, s.width_m] for s in specs], dtype=np.float64).reshape(-1, 2),
            box_path=np.repeat(np.arange(len(paths)), len(specs) + 1),
            others=~np.eye(len(specs), len(specs) + 1, dtype=bool),
            row_start=np.arange(len(specs)) * (len(specs) + 1),
            drivers=DriverArrays.stack([s.driver for s in specs]),
            brake_at_s=columns[0][0],
            brake_decel_mps2=columns[0][1],
            brake_hold_s=columns[0][2],
            change_offset_m=columns[1][0],
            change_duration_s=columns[1][1],
            change_trigger_ahead_m=columns[1][2],
        )


def agent_boxes(table: AgentTable, state: TrafficState, sim_time_s: float) -> Boxes:
    """World-frame boxes of the agents; heading and velocity include the lateral motion of a lane change."""
    if not table.specs:
        return Boxes(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    xy, path_yaw = table.paths.pose_at(table.path_index, state.s_m, state.d_m)
    lateral_mps = _lane_change_rate(table, state.lane_change_start_s, sim_time_s)
    heading = np.stack([np.cos(path_yaw), np.sin(path_yaw)], axis=1)
    normal = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    return Boxes(
        xy_m=xy,
        yaw_rad=path_yaw + np.arctan2(lateral_mps, np.maximum(state.speed_mps, 1.0)),
        extent_m=table.extent_m,
        velocity_mps=state.speed_mps[:, None] * heading + lateral_mps[:, None] * normal,
    )


def _lane_change_offset(table: AgentTable, start_s: np.ndarray, sim_time_s: float) -> np.ndarray:
    """(N,) lateral offsets (m) along a smoothstep from 0 to ``offset_m`` over each lane change's duration."""
    if np.isnan(start_s).all():  # no lane change has started (most steps): what the formula gives, in 2 calls
        return np.zeros(len(start_s))
    u = np.clip((sim_time_s - start_s) / table.change_duration_s, 0.0, 1.0)
    return np.where(np.isnan(start_s), 0.0, table.change_offset_m * u * u * (3.0 - 2.0 * u))


def _lane_change_rate(table: AgentTable, start_s: np.ndarray, sim_time_s: float) -> np.ndarray:
    """(N,) d(offset)/dt of the smoothstep lane changes, m/s."""
    if np.isnan(start_s).all():
        return np.zeros(len(start_s))
    u = (sim_time_s - start_s) / table.change_duration_s
    rate = 6.0 * u * (1.0 - u) * table.change_offset_m / table.change_duration_s
    return np.where(np.isnan(start_s) | (u < 0.0) | (u > 1.0), 0.0, rate)


def _leaders(table: AgentTable, state: TrafficState, everyone: Boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per agent: bumper-to-bumper gap (m, inf if none) to the nearest vehicle ahead in its lane within
    LEADER_SEARCH_RADIUS_M (agents and the ego, never itself), that vehicle's speed along the agent's path,
    and the ego's arc length on the agent's path."""
    n = len(table.path_index)
    along_all, across_all = table.paths.project(everyone.xy_m)  # (P, N + 1): each distinct path, every box
    yaw_all = table.paths.yaw_at(table.box_path, along_all.ravel()).reshape(along_all.shape)
    along, across, path_yaw = (a[table.path_index] for a in (along_all, across_all, yaw_all))  # (N, N + 1)
    half_along, half_across = box_half_extents(everyone.yaw_rad[None, :] - path_yaw, everyone.extent_m[None, :, :])
    distance = np.linalg.norm(everyone.xy_m[None, :, :] - everyone.xy_m[:n, None, :], axis=-1)
    s = state.s_m[:, None]
    ahead = (distance < LEADER_SEARCH_RADIUS_M) & table.others & (along > s)
    ahead &= np.abs(across - state.d_m[:, None]) < (table.half_width_m[:, None] + half_across + LANE_MATCH_MARGIN_M)
    gaps = np.where(ahead, along - s - table.half_length_m[:, None] - half_along, np.inf)
    leader = np.argmin(gaps, axis=1)  # a row with no one ahead is all inf: its gap is inf
    gap, yaw = gaps.ravel()[table.row_start + leader], path_yaw.ravel()[table.row_start + leader]
    velocity = everyone.velocity_mps[leader]
    speed_along = velocity[:, 0] * np.cos(yaw) + velocity[:, 1] * np.sin(yaw)
    return gap, np.where(gap < np.inf, speed_along, 0.0), along[:, n]


def step_traffic(
    table: AgentTable,
    state: TrafficState,
    ego: Boxes,
    sim_time_s: float,
    dt_s: float,
    boxes: Boxes | None = None,
) -> TrafficState:
    """Advance every agent by ``dt_s``: scripted events, IDM against the leader (agents and ego), integration.
    ``boxes``: ``agent_boxes(table, state, sim_time_s)`` when the caller has them already (the world keeps them).

    All agents at once in numpy: each distinct path projects every box once, the rest are (N, N + 1) arrays.
    """
    if not table.specs:
        return state
    drivers = table.drivers
    boxes = boxes if boxes is not None else agent_boxes(table, state, sim_time_s)
    everyone = Boxes(
        *(
            np.concatenate([a, b])
            for a, b in zip(
                (boxes.xy_m, boxes.yaw_rad, boxes.extent_m, boxes.velocity_mps),
                (ego.xy_m, ego.yaw_rad, ego.extent_m, ego.velocity_mps),
                strict=True,
            )
        )
    )
    gap, leader_speed, ego_along = _leaders(table, state, everyone)
    # A distracted driver starts paying attention when its time to collision drops below its threshold,
    # and acts on the leader only after its reaction time.
    closing = state.speed_mps - leader_speed
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > _EPS, gap / np.where(closing > _EPS, closing, 1.0), np.inf)
    noticed = np.where(np.isnan(state.noticed_at_s) & (ttc < drivers.attention_ttc_s), sim_time_s, state.noticed_at_s)
    acting = ~np.isnan(noticed) & (sim_time_s - noticed >= drivers.reaction_time_s)
    accel = idm_acceleration(
        state.speed_mps,
        drivers.desired_speed_mps,
        np.where(acting, gap, np.inf),
        state.speed_mps - leader_speed,
        drivers,
    )
    # Hard brake: from its start until hold_s after the car came to a stop.
    stopped = state.stopped_at_s
    braking = (sim_time_s >= table.brake_at_s) & (np.isnan(stopped) | (sim_time_s < stopped + table.brake_hold_s))
    accel = np.where(braking, -table.brake_decel_mps2, accel)
    stopped = np.where(braking & (state.speed_mps <= _EPS) & np.isnan(stopped), sim_time_s, stopped)
    accel = np.minimum(np.maximum(accel, -drivers.max_decel_mps2), drivers.max_accel_mps2)  # np.clip, unwrapped
    lane_change_start = np.where(
        np.isnan(state.lane_change_start_s) & (state.s_m - ego_along >= table.change_trigger_ahead_m),
        sim_time_s,
        state.lane_change_start_s,
    )
    speed = np.maximum(0.0, state.speed_mps + accel * dt_s)
    return replace(
        state,
        s_m=state.s_m + 0.5 * (state.speed_mps + speed) * dt_s,
        speed_mps=speed,
        d_m=_lane_change_offset(table, lane_change_start, sim_time_s + dt_s),
        lane_change_start_s=lane_change_start,
        noticed_at_s=noticed,
        stopped_at_s=stopped,
    )
