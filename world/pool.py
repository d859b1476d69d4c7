"""WorldPool: K mock-world episodes stepped as one batch (issue 30, item 1).

A world process that runs many worlds steps them together: every slot's agents live in one table
(``world.traffic.TrafficLayout``, struct of arrays with fixed slot regions), every slot's ego in (K,) arrays
(``world.ego.EgoArrays``), and one ``apply`` is one pass of numpy calls over the whole pool: the traffic step
(IDM, leaders within each world, scripted hard brakes and lane changes), the kinematic ego, the agents' boxes
and the collision pre-test. The arithmetic is the one ``MockWorld`` runs (the same functions: ``step_layout``,
``kinematic_ego_step``, ``near_ego``/``collision_with``), so every episode's observations and outcome are, to
the bit, what a lone ``MockWorld`` gives, whatever K and whichever slots episodes land in.

Interface (what a world process drives)::

    pool = WorldPool(size=K, vehicle=None, ego_model=None, camera=None)   # MockWorld's options
    pool.reset(slot, scenario_name, seed, episode_id)   # start an episode in a slot (idle or not)
    pool.active -> np.ndarray[bool] (K,)                 # slots with an episode
    pool.done(slot) -> bool; pool.episode_metrics(slot) -> EpisodeMetrics
    pool.map_message(slot, world_id) -> MapMessage; pool.road_map(slot) -> RoadMap
    pool.observation(slot, world_id) -> Observation     # exactly MockWorld.observation
    pool.apply(actions: Mapping[int, Action]) -> None   # one step of every slot named, the rest stand still
    pool.release(slot)                                  # the slot becomes idle
    pool.observation_arrays(slots) -> ObservationArrays # the same content as arrays, for a batched message
    pool.apply_arrays(slots, trajectories_world (S, 12, 3), dt_s (S,))  # apply without Action objects

A slot index outside 0..K-1 (or not an int) raises ``IndexError``; an idle slot asked for its episode
(observation, apply, metrics, ...) raises ``IdleSlotError``.

What stays per world: ``reset`` (drawing the scenario, writing its rows), building an ``Observation`` (pydantic)
and its camera detections, converting an ``Action``'s waypoints to an array (``apply_arrays`` takes arrays),
classifying a collision once two boxes are within reach (a few pairs in a whole episode), and the ego of any
model but ``KinematicEgo`` (``DynamicEgo`` substeps its tyre forces in scalar code: it is stepped one slot at a
time, with the same results as a lone world).
"""

import hashlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np

from bridge.convert import observation_from_scene, trajectory_array
from model.evaluation.episodes import EpisodeMetrics
from model.polyline import Path, PathBundle, pose_at
from model.scene import AGENT_CLASSES, RoadMap, SceneFrame
from unity_protocol.messages import (
    Action,
    CollisionEvent,
    CollisionType,
    Environment,
    MapMessage,
    Observation,
    VehicleParams,
)
from world.camera import CameraConfig, camera_frame
from world.collisions import box_corners, collision_with, near_ego
from world.ego import EgoArrays, EgoModel, KinematicEgo, VehicleState, kinematic_ego_step
from world.scenarios import Scenario, make_scenario
from world.sim import CAMERA_NOISE_STREAM, DT_S, route_map_message, route_road_map
from world.traffic import Boxes, TrafficLayout, TrafficState, initial_state, layout_boxes, step_layout

# A region's row count grows in steps of this many agents (a scenario with more agents than any before
# re-lays the whole table, which is per-episode work; steps of 8 make that rare).
_CAPACITY_STEP = 8
# The registry of path geometries starts again from the running episodes' paths once it holds this many (the
# suite's scenarios share 5; a tree over a few hundred paths' points still builds in milliseconds).
MAX_REGISTERED_PATHS = 256


class IdleSlotError(RuntimeError):
    """The slot has no episode: ``reset`` it first."""


@dataclass(frozen=True)
class ObservationArrays:
    """What ``observation`` says of S slots, as arrays: agent rows of slot ``slots[i]`` are
    ``agent_offsets[i]:agent_offsets[i + 1]``. Units in the names, world frame; the values are the ones the
    pydantic ``Observation`` carries (before its wire encoding)."""

    slots: np.ndarray  # (S,)
    episode_id: np.ndarray  # (S,) int64
    step: np.ndarray  # (S,) int64
    sim_time_s: np.ndarray  # (S,)
    ego_xy_m: np.ndarray  # (S, 2)
    ego_yaw_rad: np.ndarray  # (S,)
    ego_extent_m: np.ndarray  # (S, 2) length, width
    ego_velocity_mps: np.ndarray  # (S, 2)
    ego_yaw_rate_radps: np.ndarray  # (S,)
    ego_steering_rad: np.ndarray  # (S,)
    agent_offsets: np.ndarray  # (S + 1,)
    agents_xy_m: np.ndarray  # (A, 2)
    agents_yaw_rad: np.ndarray  # (A,)
    agents_extent_m: np.ndarray  # (A, 2)
    agents_velocity_mps: np.ndarray  # (A, 2)
    agents_class: np.ndarray  # (A,) index into model.scene.AGENT_CLASSES
    agents_track_id: np.ndarray  # (A,)
    collisions: tuple[tuple[CollisionEvent, ...], ...]  # per slot: the collisions of its last step
    environment: tuple[Environment, ...]


def _path_key(path: Path) -> bytes:
    """A path's geometry as a key: scenarios build their paths anew, equal paths share one registry entry."""
    return hashlib.blake2b(b"".join(a.tobytes() for a in (path.points, path.s, path.heading)), digest_size=16).digest()


class _PathRegistry:
    """Every distinct path geometry the pool has seen since it last started again, in one ``PathBundle``
    (numbering stable: new paths are appended). The suite's scenarios use a handful of the town's lanes."""

    def __init__(self) -> None:
        self._number: dict[bytes, int] = {}
        self.bundle = PathBundle.of(())

    def numbers(self, paths: Sequence[Path]) -> np.ndarray:
        added: list[Path] = []
        for path in paths:
            key = _path_key(path)
            if key not in self._number:
                self._number[key] = len(self.bundle.paths) + len(added)
                added.append(path)
        if added:
            self.bundle = PathBundle.of(self.bundle.paths + tuple(added))
        return np.array([self._number[_path_key(p)] for p in paths], dtype=np.int64)


def _empty_traffic(rows: int) -> TrafficState:
    """The state of empty rows: parked, attentive, no event."""
    nan = np.full(rows, np.nan)
    return TrafficState(np.zeros(rows), np.zeros(rows), np.zeros(rows), nan, np.full(rows, -np.inf), nan.copy())


class WorldPool:
    """K slots, each an episode of the mock world or idle; ``apply`` steps the named slots in one batch."""

    def __init__(
        self,
        size: int,
        vehicle: VehicleParams | None = None,
        ego_model: EgoModel | None = None,
        camera: CameraConfig | None = None,
    ) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"a pool has at least one slot, got size={size!r}")
        self.size = size
        self.vehicle = vehicle or VehicleParams()
        self.ego_model = ego_model or KinematicEgo(self.vehicle)
        self.camera = camera
        self._extent_m = np.array([self.vehicle.length_m, self.vehicle.width_m])
        self._registry = _PathRegistry()
        self._layout = TrafficLayout(size, 0, 0, self._registry.bundle)
        self._traffic = _empty_traffic(0)
        self._boxes = Boxes(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
        self._counted = np.zeros(0, dtype=bool)  # per row: collision counted already (empty rows: always)
        self._active = np.zeros(size, dtype=bool)
        self._step = np.zeros(size, dtype=np.int64)
        self._duration_s = np.zeros(size)
        self._ego = EgoArrays.of([VehicleState()] * size)
        self._path_xy_m = np.zeros((size, 1, 2))  # the egos' paths, grown as episodes get longer
        self._scenario: list[Scenario | None] = [None] * size
        self._episode_id = [0] * size
        self._path_numbers = [np.zeros(0, dtype=np.int64)] * size
        self._camera_rng: list[np.random.Generator | None] = [None] * size
        self._agents_class = [np.zeros(0, dtype=np.int64)] * size
        self._agents_track_id = [np.zeros(0, dtype=np.int64)] * size
        self._collided: list[dict[int, CollisionType]] = [{} for _ in range(size)]
        self._new_collisions: list[tuple[int, list[CollisionEvent]]] = [(-1, [])] * size  # (step, events)

    # -- episodes ------------------------------------------------------------------------------------------

    def reset(self, slot: int, scenario_name: str, seed: int, episode_id: int) -> None:
        """Start an episode of ``scenario_name`` drawn from ``seed`` in ``slot`` (ending whatever ran there)."""
        self._index(slot)
        scenario = make_scenario(scenario_name, seed)
        table = scenario.agent_table
        count, paths = len(table.specs), table.paths.paths
        if len(self._registry.bundle.paths) >= MAX_REGISTERED_PATHS:
            self._forget_paths()
        numbers = self._register(scenario)
        self._layout.paths = self._registry.bundle
        if count > self._layout.capacity or len(paths) > self._layout.path_capacity:
            self._grow(count, len(paths))
        self._scenario[slot], self._episode_id[slot], self._path_numbers[slot] = scenario, episode_id, numbers
        self._layout.write(slot, table, numbers)
        rows = self._rows(slot)
        start = initial_state(table.specs)
        for name in (f.name for f in fields(TrafficState)):
            column = getattr(self._traffic, name)
            column[rows] = getattr(_empty_traffic(1), name)[0]
            column[rows[:count]] = getattr(start, name)
        self._counted[rows] = True
        self._counted[rows[:count]] = False
        (xy,), (yaw,) = pose_at(scenario.ego_path, np.array([scenario.ego_s0_m]))
        ego = VehicleState(x_m=float(xy[0]), y_m=float(xy[1]), yaw_rad=float(yaw), speed_mps=scenario.ego_speed0_mps)
        self._ego.put(np.array([slot]), EgoArrays.of([ego]))
        self._active[slot], self._step[slot], self._duration_s[slot] = True, 0, scenario.duration_s
        self._path_xy_m[slot, 0] = self._ego.position_m()[slot]
        self._camera_rng[slot] = np.random.default_rng([seed, CAMERA_NOISE_STREAM])
        self._agents_class[slot] = np.array([AGENT_CLASSES.index(s.label) for s in table.specs], dtype=np.int64)
        self._agents_track_id[slot] = np.array([s.track_id for s in table.specs], dtype=np.int64)
        self._agents_class[slot].flags.writeable = self._agents_track_id[slot].flags.writeable = False
        self._collided[slot], self._new_collisions[slot] = {}, (0, [])
        self._boxes = layout_boxes(self._layout, self._traffic, self._sim_time_rows())
        self._detect_collisions(self._layout.row_slot == slot)

    def release(self, slot: int) -> None:
        """``slot`` becomes idle (its rows empty); ``reset`` starts a new episode there."""
        self._index(slot)
        if self._layout.capacity:
            self._layout.clear(slot)
            rows = self._rows(slot)
            for name in (f.name for f in fields(TrafficState)):
                getattr(self._traffic, name)[rows] = getattr(_empty_traffic(1), name)[0]
            self._counted[rows] = True
        self._active[slot], self._scenario[slot], self._camera_rng[slot] = False, None, None
        self._ego.put(np.array([slot]), EgoArrays.of([VehicleState()]))

    @property
    def active(self) -> np.ndarray:
        """(K,) bool: which slots have an episode (a copy)."""
        return self._active.copy()

    def done(self, slot: int) -> bool:
        return bool(self._step[slot] * DT_S >= self._require(slot).duration_s - 1e-9)

    def episode_metrics(self, slot: int) -> EpisodeMetrics:
        scenario, step = self._require(slot), int(self._step[slot])
        return EpisodeMetrics.of_drive(
            scenario.name,
            scenario.seed,
            self._episode_id[slot],
            step,
            list(self._path_xy_m[slot, : step + 1]),
            self._collided[slot],
        )

    def map_message(self, slot: int, world_id: str) -> MapMessage:
        scenario = self._require(slot)
        return route_map_message(scenario.route).model_copy(
            update={
                "world_id": world_id,
                "episode_id": self._episode_id[slot],
                "scenario": scenario.name,
                "seed": scenario.seed,
            }
        )

    def road_map(self, slot: int) -> RoadMap:
        return route_road_map(self._require(slot).route)

    # -- what the planner sees ------------------------------------------------------------------------------

    def scene(self, slot: int) -> SceneFrame:
        """``MockWorld.scene`` of the slot's episode."""
        self._require(slot)
        rows = self._rows(slot)[: len(self._agents_track_id[slot])]
        return SceneFrame(
            ego_xy_m=self._ego.position_m()[slot],
            ego_yaw_rad=float(self._ego.yaw_rad[slot]),
            ego_extent_m=self._extent_m.copy(),
            ego_velocity_mps=self._ego.velocity_mps()[slot],
            agents_xy_m=self._boxes.xy_m[rows],
            agents_yaw_rad=self._boxes.yaw_rad[rows],
            agents_extent_m=self._layout.extent_m[rows],
            agents_velocity_mps=self._boxes.velocity_mps[rows],
            agents_class=self._agents_class[slot],
            agents_track_id=self._agents_track_id[slot],
            sim_time_s=int(self._step[slot]) * DT_S,
        )

    def observation(self, slot: int, world_id: str) -> Observation:
        """``MockWorld.observation`` of the slot's episode (the camera's noise from the slot's own stream)."""
        scene, rng = self.scene(slot), self._camera_rng[slot]
        return observation_from_scene(
            scene,
            world_id,
            self._episode_id[slot],
            int(self._step[slot]),
            self._collisions_now(slot),
            yaw_rate_radps=float(self._ego.yaw_rate_radps[slot]),
            steering_rad=float(self._ego.steering_rad[slot]),
            environment=self._require(slot).environment,
            camera=None if self.camera is None or rng is None else camera_frame(self.camera, scene, rng),
        )

    def observation_arrays(self, slots: Sequence[int] | np.ndarray) -> ObservationArrays:
        """What ``observation`` gives for each of ``slots`` (active ones), as concatenated arrays, without a
        pydantic object per world (the camera's detections are not in it)."""
        index = self._active_slots(slots)
        counts = np.array([len(self._agents_track_id[s]) for s in index.tolist()], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        rows = np.repeat(index * self._layout.capacity - offsets[:-1], counts) + np.arange(offsets[-1])
        listed = index.tolist()
        return ObservationArrays(
            slots=index,
            episode_id=np.array([self._episode_id[s] for s in listed], dtype=np.int64),
            step=self._step[index],
            sim_time_s=self._step[index] * DT_S,
            ego_xy_m=self._ego.position_m()[index],
            ego_yaw_rad=self._ego.yaw_rad[index],
            ego_extent_m=np.broadcast_to(self._extent_m, (len(index), 2)).copy(),
            ego_velocity_mps=self._ego.velocity_mps()[index],
            ego_yaw_rate_radps=self._ego.yaw_rate_radps[index],
            ego_steering_rad=self._ego.steering_rad[index],
            agent_offsets=offsets,
            agents_xy_m=self._boxes.xy_m[rows],
            agents_yaw_rad=self._boxes.yaw_rad[rows],
            agents_extent_m=self._layout.extent_m[rows],
            agents_velocity_mps=self._boxes.velocity_mps[rows],
            agents_class=np.concatenate([np.zeros(0, dtype=np.int64), *(self._agents_class[s] for s in listed)]),
            agents_track_id=np.concatenate([np.zeros(0, dtype=np.int64), *(self._agents_track_id[s] for s in listed)]),
            collisions=tuple(tuple(self._collisions_now(s)) for s in listed),
            environment=tuple(self._require(s).environment for s in listed),
        )

    # -- the step -------------------------------------------------------------------------------------------

    def apply(self, actions: Mapping[int, Action]) -> None:
        """One step of every slot in ``actions`` (its ego follows its action); the other slots stand still."""
        slots = self._active_slots(list(actions))
        if not len(slots):
            return
        listed = slots.tolist()
        if isinstance(self.ego_model, KinematicEgo):
            plans = np.stack([trajectory_array(actions[s].trajectory_world) for s in listed])
            self.apply_arrays(slots, plans, np.array([actions[s].dt_s for s in listed]))
            return
        model = self.ego_model

        def one_at_a_time(egos: EgoArrays) -> EgoArrays:
            return EgoArrays.of(
                [
                    model.step(egos.state(i), actions[s], self._require(s).environment, DT_S)
                    for i, s in enumerate(listed)
                ]
            )

        self._advance(slots, one_at_a_time)

    def apply_arrays(self, slots: Sequence[int] | np.ndarray, trajectories_world: np.ndarray, dt_s: np.ndarray) -> None:
        """``apply`` from arrays: ``trajectories_world`` (S, T, 3) x_m, y_m, yaw_rad world frame and ``dt_s``
        (S,) their waypoint spacing, for the distinct active ``slots``. The kinematic ego only (another ego model
        needs the Action's controls: use ``apply``)."""
        index = self._active_slots(slots)
        if not isinstance(self.ego_model, KinematicEgo):
            raise TypeError(f"apply_arrays steps the kinematic ego, this pool's is {type(self.ego_model).__name__}")
        plans, spacing = np.asarray(trajectories_world, dtype=np.float64), np.asarray(dt_s, dtype=np.float64)
        if plans.ndim != 3 or plans.shape[0] != len(index) or plans.shape[1] < 2 or plans.shape[2] != 3:
            raise ValueError(f"trajectories_world must be ({len(index)}, T >= 2, 3), got {plans.shape}")
        if spacing.shape != (len(index),) or not (np.isfinite(spacing).all() and (spacing > 0).all()):
            raise ValueError(f"dt_s must be ({len(index)},) positive finite seconds")
        model = self.ego_model
        self._advance(index, lambda egos: kinematic_ego_step(egos, plans, spacing, model.vehicle, model.gains, DT_S))

    def _advance(self, slots: np.ndarray, step_egos: Callable[[EgoArrays], EgoArrays]) -> None:
        """Traffic reacts to where the egos are, the egos move, boxes and collisions follow: ``MockWorld.apply``
        for every slot in ``slots`` at once (rows of other slots are computed and dropped)."""
        layout = self._layout
        stepped = np.zeros(self.size, dtype=bool)
        stepped[slots] = True
        if layout.capacity:
            rows = stepped[layout.row_slot]
            egos = Boxes(
                self._ego.position_m(),
                self._ego.yaw_rad.copy(),
                np.broadcast_to(self._extent_m, (self.size, 2)),
                self._ego.velocity_mps(),
            )
            moved = step_layout(layout, self._traffic, self._boxes, egos, self._sim_time_rows(), DT_S)
            self._traffic = TrafficState(
                *(np.where(rows, getattr(moved, f.name), getattr(self._traffic, f.name)) for f in fields(TrafficState))
            )
        self._ego.put(slots, step_egos(self._ego.take(slots)))
        self._step[slots] += 1
        steps = self._step[slots]
        if steps.max() >= self._path_xy_m.shape[1]:
            self._path_xy_m = np.concatenate([self._path_xy_m, np.zeros_like(self._path_xy_m)], axis=1)
        self._path_xy_m[slots, steps] = self._ego.position_m()[slots]
        if layout.capacity:
            self._boxes = layout_boxes(layout, self._traffic, self._sim_time_rows())
            self._detect_collisions(rows)

    def _detect_collisions(self, rows: np.ndarray) -> None:
        """``MockWorld._detect_collisions`` for the agents in ``rows`` (A,) bool: the reach test on all of them
        at once, the overlap test and the l5kit classification on the few within reach."""
        layout, boxes = self._layout, self._boxes
        ego_xy = self._ego.position_m()
        near = near_ego(ego_xy[layout.row_slot], self._extent_m, boxes.xy_m, layout.extent_m)
        for row in np.flatnonzero(near & rows & ~self._counted).tolist():
            slot = int(layout.row_slot[row])
            corners = box_corners(ego_xy[slot], float(self._ego.yaw_rad[slot]), self._extent_m)
            kind = collision_with(corners, boxes.xy_m[row], boxes.yaw_rad[row], layout.extent_m[row])
            if kind is None:
                continue
            self._counted[row] = True
            track_id = int(self._agents_track_id[slot][row - slot * layout.capacity])
            if track_id not in self._collided[slot]:
                self._collided[slot][track_id] = kind
                step = int(self._step[slot])
                event = CollisionEvent(track_id=track_id, type=kind, sim_time_s=step * DT_S)
                stamp, events = self._new_collisions[slot]
                self._new_collisions[slot] = (step, [*events, event] if stamp == step else [event])

    # -- bookkeeping ----------------------------------------------------------------------------------------

    def _register(self, scenario: Scenario) -> np.ndarray:
        """(P,) the registry numbers of the scenario's distinct agent paths, in its table's order (the ego's path
        is registered too, so that the bundle has a path for empty rows even in a pool of empty roads)."""
        paths = scenario.agent_table.paths.paths
        return self._registry.numbers((*paths, scenario.ego_path))[: len(paths)]

    def _forget_paths(self) -> None:
        """Start the path registry again from the running episodes' paths: scenarios with path geometries of
        their own would otherwise grow it without end."""
        self._registry = _PathRegistry()
        for slot, scenario in enumerate(self._scenario):
            if scenario is not None:
                self._path_numbers[slot] = self._register(scenario)
        self._grow(0, 0)

    def _grow(self, count: int, paths: int) -> None:
        """Re-lay the table for worlds of up to ``count`` agents on ``paths`` distinct paths (rare), on the
        registry's bundle as it is now."""
        old, capacity = self._layout, max(self._layout.capacity, -(-count // _CAPACITY_STEP) * _CAPACITY_STEP)
        layout = TrafficLayout(self.size, capacity, max(old.path_capacity, paths), self._registry.bundle)
        for slot, scenario in enumerate(self._scenario):
            if scenario is not None:
                layout.write(slot, scenario.agent_table, self._path_numbers[slot])
        traffic, counted = _empty_traffic(self.size * capacity), np.ones(self.size * capacity, dtype=bool)
        for name in (f.name for f in fields(TrafficState)):
            getattr(traffic, name).reshape(self.size, capacity)[:, : old.capacity] = getattr(
                self._traffic, name
            ).reshape(self.size, old.capacity)
        counted.reshape(self.size, capacity)[:, : old.capacity] = self._counted.reshape(self.size, old.capacity)
        self._layout, self._traffic, self._counted = layout, traffic, counted

    def _sim_time_rows(self) -> np.ndarray:
        """(A,) the sim time of each row's world (what a lone world computes: its step times DT_S)."""
        return (self._step * DT_S)[self._layout.row_slot]

    def _rows(self, slot: int) -> np.ndarray:
        capacity = self._layout.capacity
        return np.arange(slot * capacity, (slot + 1) * capacity)

    def _collisions_now(self, slot: int) -> list[CollisionEvent]:
        stamp, events = self._new_collisions[slot]
        return list(events) if stamp == self._step[slot] else []

    def _index(self, slot: object) -> int:
        if isinstance(slot, bool) or not isinstance(slot, int | np.integer) or not 0 <= slot < self.size:
            raise IndexError(f"slot {slot!r} is not one of this pool's 0..{self.size - 1}")
        return int(slot)

    def _require(self, slot: int) -> Scenario:
        scenario = self._scenario[self._index(slot)]
        if scenario is None:
            raise IdleSlotError(f"slot {slot} is idle: WorldPool.reset(slot, scenario, seed, episode_id) first")
        return scenario

    def _active_slots(self, slots: Sequence[int] | np.ndarray) -> np.ndarray:
        """``slots`` as an int array, each a valid, active slot named once."""
        listed = [self._index(s) for s in (slots.tolist() if isinstance(slots, np.ndarray) else slots)]
        for slot in listed:
            self._require(slot)
        if len(set(listed)) != len(listed):
            raise ValueError(f"a slot is named twice in {listed}")
        return np.array(listed, dtype=np.int64)
