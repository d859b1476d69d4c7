"""Traffic: agents that follow paths along lanes with the intelligent driver model (IDM, Treiber
et al. 2000), against the nearest vehicle ahead on their path (the ego included).

Pure functions over typed state: ``TrafficState`` is replaced, never mutated. Each agent drives at
arc length ``s`` along its own ``Path`` with a lateral offset ``d`` (non-zero during a scripted
lane change). Scripted behaviour a scenario needs (hard braking, cutting in, a distracted driver)
is data on the agent (``AgentSpec``), not code in the scenario.
"""

from dataclasses import dataclass, field, fields, replace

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
    """The agents' specs and what traffic's step needs of them as (N,) arrays. Built once per scenario, which
    owns it (``Scenario.agent_table``), so every step of an episode uses the same arrays; ``layout`` is the
    scenario alone as a one-world ``TrafficLayout`` (what ``step_traffic`` steps)."""

    specs: tuple[AgentSpec, ...]
    paths: PathBundle  # the distinct paths
    path_index: np.ndarray  # (N,) index into paths
    half_length_m: np.ndarray  # (N,) half of each agent's length
    half_width_m: np.ndarray
    extent_m: np.ndarray  # (N, 2)
    drivers: DriverArrays
    brake_at_s: np.ndarray  # NaN: no hard brake
    brake_decel_mps2: np.ndarray
    brake_hold_s: np.ndarray
    change_offset_m: np.ndarray  # 0 and NaN trigger: no lane change
    change_duration_s: np.ndarray
    change_trigger_ahead_m: np.ndarray
    layout: "TrafficLayout" = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        layout = TrafficLayout(1, len(self.specs), len(self.paths.paths), self.paths)
        layout.write(0, self, np.arange(len(self.paths.paths)))
        object.__setattr__(self, "layout", layout)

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
            drivers=DriverArrays.stack([s.driver for s in specs]),
            brake_at_s=columns[0][0],
            brake_decel_mps2=columns[0][1],
            brake_hold_s=columns[0][2],
            change_offset_m=columns[1][0],
            change_duration_s=columns[1][1],
            change_trigger_ahead_m=columns[1][2],
        )


# What an empty row of a layout holds: a parked, attentive car on path 0 that no one sees (``valid`` is false
# for it everywhere), with finite numbers so that computing it never warns.
_EMPTY_DRIVER = DriverParams(desired_speed_mps=1.0)
_ROW_FIELDS = (
    "half_length_m",
    "half_width_m",
    "brake_at_s",
    "brake_decel_mps2",
    "brake_hold_s",
    "change_offset_m",
    "change_duration_s",
    "change_trigger_ahead_m",
)
_EMPTY_ROW = dict(
    half_length_m=2.25,
    half_width_m=0.95,
    brake_at_s=np.nan,
    brake_decel_mps2=0.0,
    brake_hold_s=0.0,
    change_offset_m=0.0,
    change_duration_s=1.0,
    change_trigger_ahead_m=np.nan,
)


class TrafficLayout:
    """The agents of ``slots`` worlds as one table (struct of arrays): world k owns rows k * capacity ..
    k * capacity + its agent count - 1, the rest of its region is empty. Every step is one pass of numpy calls
    over all rows, whatever the worlds; a row sees only the boxes of its own world.

    The leader search is an (A, W) array, A = slots * capacity rows, W = capacity + 1 columns: column c < capacity
    is agent c of the row's world, the last column the world's ego (the box order of one world's ``_leaders``,
    padded, so argmin's first minimum is the same). ``valid`` masks out the row itself and empty columns. Each
    world's distinct paths project each of its W boxes once: queries (slot, local path p, column c), flattened.

    Mutable on purpose: a pool writes a world's region when an episode starts there (``write``); one scenario's
    own layout (``AgentTable.layout``) is written once and then only read."""

    def __init__(self, slots: int, capacity: int, path_capacity: int, paths: PathBundle) -> None:
        self.slots, self.capacity, self.path_capacity, self.paths = slots, capacity, path_capacity, paths
        rows, width = slots * capacity, capacity + 1
        self.row_slot = np.repeat(np.arange(slots), capacity)  # (A,) the world of each row
        self.row_valid = np.zeros(rows, dtype=bool)
        self.path_index = np.zeros(rows, dtype=np.int64)  # into ``paths``
        self.local_path = np.zeros(rows, dtype=np.int64)  # into the world's own distinct paths
        empty = {name: np.full(rows, _EMPTY_ROW[name], dtype=np.float64) for name in _ROW_FIELDS}
        self.half_length_m, self.half_width_m = empty["half_length_m"], empty["half_width_m"]
        self.brake_at_s, self.brake_decel_mps2 = empty["brake_at_s"], empty["brake_decel_mps2"]
        self.brake_hold_s, self.change_offset_m = empty["brake_hold_s"], empty["change_offset_m"]
        self.change_duration_s = empty["change_duration_s"]
        self.change_trigger_ahead_m = empty["change_trigger_ahead_m"]
        self.extent_m = np.column_stack([2.0 * self.half_length_m, 2.0 * self.half_width_m])
        self.drivers = DriverArrays.stack([_EMPTY_DRIVER] * rows)
        column = np.arange(width)
        # (A, W) index into ``everyone`` (the A agent rows, then the slots' egos) of each column of a row
        self.box = np.where(
            column < capacity, capacity * self.row_slot[:, None] + column, rows + self.row_slot[:, None]
        )
        self.valid = np.zeros((rows, width), dtype=bool)
        queries = np.broadcast_to(self.box[::capacity][:, None, :], (slots, path_capacity, width)) if rows else None
        self.query_box = np.zeros(0, dtype=np.int64) if queries is None else queries.reshape(-1).copy()
        self.query_path = np.zeros(slots * path_capacity * width, dtype=np.int64)  # into ``paths``
        self.pair_query = np.zeros((rows, width), dtype=np.int64)  # (A, W) index into the queries
        self._valid_pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._refresh_pairs(np.arange(rows))

    def valid_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, column and box (index into ``everyone``) of every true entry of ``valid``, row-major: the pairs
        the leader search looks at (found again only after a ``write`` or ``clear``)."""
        if self._valid_pairs is None:
            row, column = np.nonzero(self.valid)
            self._valid_pairs = (row, column, self.box[row, column])
        return self._valid_pairs

    def write(self, slot: int, table: AgentTable, path_numbers: np.ndarray) -> None:
        """World ``slot`` holds ``table``'s agents from now on; ``path_numbers`` (P,) are its distinct paths'
        indices in ``paths``. Needs ``len(table.specs) <= capacity`` and ``P <= path_capacity``."""
        self.clear(slot)
        n, rows = len(table.specs), self._region(slot)
        own = rows[:n]
        self.row_valid[own] = True
        self.local_path[own] = table.path_index
        self.path_index[own] = path_numbers[table.path_index]
        for name in _ROW_FIELDS:
            getattr(self, name)[own] = getattr(table, name)
        self.extent_m[own] = table.extent_m
        for driver_field in fields(DriverArrays):
            getattr(self.drivers, driver_field.name)[own] = getattr(table.drivers, driver_field.name)
        self.valid[own, :n] = ~np.eye(n, dtype=bool)
        self.valid[own, self.capacity] = True  # the ego
        width = self.capacity + 1
        first = slot * self.path_capacity * width
        self.query_path[first : first + len(path_numbers) * width] = np.repeat(path_numbers, width)
        self._refresh_pairs(own)

    def clear(self, slot: int) -> None:
        """World ``slot`` has no agents."""
        rows = self._region(slot)
        self.row_valid[rows] = False
        self.valid[rows] = False
        self.local_path[rows] = self.path_index[rows] = 0
        for name in _ROW_FIELDS:
            getattr(self, name)[rows] = _EMPTY_ROW[name]
        self.extent_m[rows] = [2.0 * _EMPTY_ROW["half_length_m"], 2.0 * _EMPTY_ROW["half_width_m"]]
        for driver_field in fields(DriverArrays):
            getattr(self.drivers, driver_field.name)[rows] = getattr(_EMPTY_DRIVER, driver_field.name)
        width = self.capacity + 1
        first = slot * self.path_capacity * width
        self.query_path[first : first + self.path_capacity * width] = 0
        self._refresh_pairs(rows)

    def _region(self, slot: int) -> np.ndarray:
        return np.arange(slot * self.capacity, (slot + 1) * self.capacity)

    def _refresh_pairs(self, rows: np.ndarray) -> None:
        self._valid_pairs = None
        width = self.capacity + 1
        base = (self.row_slot[rows] * self.path_capacity + self.local_path[rows]) * width
        self.pair_query[rows] = base[:, None] + np.arange(width)


def agent_boxes(table: AgentTable, state: TrafficState, sim_time_s: float) -> Boxes:
    """World-frame boxes of the agents; heading and velocity include the lateral motion of a lane change."""
    if not table.specs:
        return Boxes(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
    return layout_boxes(table.layout, state, sim_time_s)


def layout_boxes(layout: TrafficLayout, state: TrafficState, sim_time_s: float | np.ndarray) -> Boxes:
    """``agent_boxes`` of every row of ``layout``; ``sim_time_s`` a number or (A,) each row's world's time."""
    xy, path_yaw = layout.paths.pose_at(layout.path_index, state.s_m, state.d_m)
    lateral_mps = _lane_change_rate(layout, state.lane_change_start_s, sim_time_s)
    heading = np.stack([np.cos(path_yaw), np.sin(path_yaw)], axis=1)
    normal = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    return Boxes(
        xy_m=xy,
        yaw_rad=path_yaw + np.arctan2(lateral_mps, np.maximum(state.speed_mps, 1.0)),
        extent_m=layout.extent_m,
        velocity_mps=state.speed_mps[:, None] * heading + lateral_mps[:, None] * normal,
    )


def _lane_change_offset(layout: TrafficLayout, start_s: np.ndarray, sim_time_s: float | np.ndarray) -> np.ndarray:
    """(N,) lateral offsets (m) along a smoothstep from 0 to ``offset_m`` over each lane change's duration."""
    if np.isnan(start_s).all():  # no lane change has started (most steps): what the formula gives, in 2 calls
        return np.zeros(len(start_s))
    u = np.clip((sim_time_s - start_s) / layout.change_duration_s, 0.0, 1.0)
    return np.where(np.isnan(start_s), 0.0, layout.change_offset_m * u * u * (3.0 - 2.0 * u))


def _lane_change_rate(layout: TrafficLayout, start_s: np.ndarray, sim_time_s: float | np.ndarray) -> np.ndarray:
    """(N,) d(offset)/dt of the smoothstep lane changes, m/s."""
    if np.isnan(start_s).all():
        return np.zeros(len(start_s))
    u = (sim_time_s - start_s) / layout.change_duration_s
    rate = 6.0 * u * (1.0 - u) * layout.change_offset_m / layout.change_duration_s
    return np.where(np.isnan(start_s) | (u < 0.0) | (u > 1.0), 0.0, rate)


def _leaders(layout: TrafficLayout, state: TrafficState, everyone: Boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: bumper-to-bumper gap (m, inf if none) to the nearest vehicle ahead in its lane within
    LEADER_SEARCH_RADIUS_M (agents and the ego of its world, never itself), that vehicle's speed along the row's
    path, and the ego's arc length on the row's path (NaN where no lane change waits for it).

    Only the (path, box) pairs that can matter are projected: a box within the radius of an agent on the path,
    and the ego on the path of an agent whose lane change waits for it (the projection is most of the cost)."""
    rows, box = len(layout.row_slot), layout.box
    row, column, other = layout.valid_pairs()
    x, y = everyone.xy_m[:, 0], everyone.xy_m[:, 1]
    dx, dy = x[other] - x[row], y[other] - y[row]
    near = np.sqrt(dx * dx + dy * dy) < LEADER_SEARCH_RADIUS_M  # np.linalg.norm's sum of squares, to the bit
    row, column, other = row[near], column[near], other[near]
    pair = layout.pair_query[row, column]
    waiting = np.isnan(state.lane_change_start_s) & np.isfinite(layout.change_trigger_ahead_m)
    ego_query = layout.pair_query[:, layout.capacity]
    wanted = np.zeros(len(layout.query_path), dtype=bool)
    wanted[pair] = True
    wanted[ego_query[waiting]] = True
    asked = np.flatnonzero(wanted)
    along_q, across_q, yaw_q = np.full(len(wanted), np.nan), np.full(len(wanted), np.nan), np.full(len(wanted), np.nan)
    along_q[asked], across_q[asked] = layout.paths.project_pairs(
        layout.query_path[asked], everyone.xy_m[layout.query_box[asked]]
    )
    yaw_q[asked] = layout.paths.yaw_at(layout.query_path[asked], along_q[asked])
    along, across, path_yaw = along_q[pair], across_q[pair], yaw_q[pair]
    half_along, half_across = box_half_extents(everyone.yaw_rad[other] - path_yaw, everyone.extent_m[other])
    s = state.s_m[row]
    ahead = along > s
    ahead &= np.abs(across - state.d_m[row]) < (layout.half_width_m[row] + half_across + LANE_MATCH_MARGIN_M)
    gaps = np.full(box.shape, np.inf)
    gaps[row[ahead], column[ahead]] = (along - s - layout.half_length_m[row] - half_along)[ahead]
    leader = np.argmin(gaps, axis=1)  # a row with no one ahead is all inf: its gap is inf
    flat = np.arange(rows) * box.shape[1] + leader
    gap, yaw = gaps.ravel()[flat], yaw_q[layout.pair_query.ravel()[flat]]
    velocity = everyone.velocity_mps[box.ravel()[flat]]
    speed_along = velocity[:, 0] * np.cos(yaw) + velocity[:, 1] * np.sin(yaw)
    return gap, np.where(gap < np.inf, speed_along, 0.0), along_q[ego_query]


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

    The scenario as a one-world layout: ``step_layout`` is the one implementation, for a pool of worlds too.
    """
    if not table.specs:
        return state
    boxes = boxes if boxes is not None else agent_boxes(table, state, sim_time_s)
    return step_layout(table.layout, state, boxes, ego, sim_time_s, dt_s)


def step_layout(
    layout: TrafficLayout,
    state: TrafficState,
    boxes: Boxes,
    egos: Boxes,
    sim_time_s: float | np.ndarray,
    dt_s: float,
) -> TrafficState:
    """``step_traffic`` of every row of ``layout``: ``boxes`` the rows' boxes now, ``egos`` one box per slot,
    ``sim_time_s`` a number or (A,) each row's world's time. All rows at once in numpy: each world's distinct
    paths project each of its boxes once, the rest are (A,) and (A, W) arrays."""
    drivers = layout.drivers
    everyone = Boxes(
        *(
            np.concatenate([a, b])
            for a, b in zip(
                (boxes.xy_m, boxes.yaw_rad, boxes.extent_m, boxes.velocity_mps),
                (egos.xy_m, egos.yaw_rad, egos.extent_m, egos.velocity_mps),
                strict=True,
            )
        )
    )
    gap, leader_speed, ego_along = _leaders(layout, state, everyone)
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
    braking = (sim_time_s >= layout.brake_at_s) & (np.isnan(stopped) | (sim_time_s < stopped + layout.brake_hold_s))
    accel = np.where(braking, -layout.brake_decel_mps2, accel)
    stopped = np.where(braking & (state.speed_mps <= _EPS) & np.isnan(stopped), sim_time_s, stopped)
    accel = np.minimum(np.maximum(accel, -drivers.max_decel_mps2), drivers.max_accel_mps2)  # np.clip, unwrapped
    lane_change_start = np.where(
        np.isnan(state.lane_change_start_s) & (state.s_m - ego_along >= layout.change_trigger_ahead_m),
        sim_time_s,
        state.lane_change_start_s,
    )
    speed = np.maximum(0.0, state.speed_mps + accel * dt_s)
    return replace(
        state,
        s_m=state.s_m + 0.5 * (state.speed_mps + speed) * dt_s,
        speed_mps=speed,
        d_m=_lane_change_offset(layout, lane_change_start, sim_time_s + dt_s),
        lane_change_start_s=lane_change_start,
        noticed_at_s=noticed,
        stopped_at_s=stopped,
    )
