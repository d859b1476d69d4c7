"""WorldPool: K episodes stepped as one batch give, to the bit, what a lone MockWorld gives (observations and
outcomes), however the episodes are spread over the slots and whenever they start; idle and bad slots are
refused with a clear error."""

import math

import numpy as np
import pytest

from bridge.convert import trajectory_array
from model.planners.constant_velocity import ConstantVelocityPlanner
from unity_protocol.codec import encode
from unity_protocol.messages import Action, Controls, VehicleParams
from world.camera import CameraConfig
from world.ego import DynamicEgo
from world.loop import plan_action
from world.pool import IdleSlotError, WorldPool
from world.scenarios import episode_spec
from world.sim import MockWorld

EPISODES = 4  # plain, lead_brake (a hard brake), cut_in (a lane change), crossing
PLANNER = ConstantVelocityPlanner()
STEPS = 80  # per episode: enough for the suite's events to happen, short enough for a loaded machine


def _action(observation, road_map, controls: Controls | None = None) -> Action:
    action = plan_action(PLANNER, observation, road_map)
    return action if controls is None else action.model_copy(update={"controls": controls})


def _alone(episode: int, world: MockWorld, controls: Controls | None = None) -> tuple[list[bytes], str]:
    """Each step's encoded observation and the outcome of ``episode`` in a lone world."""
    world.reset(*episode_spec("all", 0, episode), episode)
    wires = []
    for _ in range(STEPS):
        observation = world.observation("w")
        wires.append(encode(observation))
        world.apply(_action(observation, world.road_map, controls))
    wires.append(encode(world.observation("w")))
    return wires, world.episode_metrics.model_dump_json()


def _pooled(
    pool: WorldPool, schedule: dict[int, list[tuple[int, int]]], controls: Controls | None = None
) -> dict[int, tuple[list[bytes], str]]:
    """Run ``schedule`` (pool step -> [(slot, episode) to start then]) until every episode has run STEPS steps;
    a slot whose episode is over is released. Every running slot steps in one ``apply``."""
    running: dict[int, int] = {}
    wires: dict[int, list[bytes]] = {}
    results: dict[int, tuple[list[bytes], str]] = {}
    step = 0
    while running or any(start >= step for start in schedule):
        for slot, episode in schedule.get(step, []):
            pool.reset(slot, *episode_spec("all", 0, episode), episode)
            running[slot], wires[episode] = episode, []
        actions = {}
        for slot, episode in running.items():
            observation = pool.observation(slot, "w")
            wires[episode].append(encode(observation))
            if len(wires[episode]) <= STEPS:
                actions[slot] = _action(observation, pool.road_map(slot), controls)
        pool.apply(actions)
        for slot in [slot for slot in running if slot not in actions]:
            episode = running.pop(slot)
            results[episode] = (wires[episode], pool.episode_metrics(slot).model_dump_json())
            pool.release(slot)
        step += 1
    return results


@pytest.fixture(scope="module")
def alone() -> dict[int, tuple[list[bytes], str]]:
    world = MockWorld()
    return {episode: _alone(episode, world) for episode in range(EPISODES)}


def test_a_pool_of_one_is_a_lone_world(alone):
    pool = WorldPool(1)
    schedule = {index * (STEPS + 1): [(0, episode)] for index, episode in enumerate(range(EPISODES))}
    assert _pooled(pool, schedule) == alone


def test_staggered_episodes_in_a_pool_of_five_are_each_a_lone_world(alone):
    """Episodes start at different steps in scattered slots (two slots stay idle throughout, one is reused
    after its first episode ended), and every observation and outcome is what the lone world gave."""
    pool = WorldPool(5)
    schedule = {0: [(3, 2)], 5: [(0, 0)], 17: [(4, 1)], 3 + STEPS: [(3, 3)]}
    assert _pooled(pool, schedule) == alone


def test_a_pool_that_forgets_its_path_registry_at_every_reset_still_steps_as_a_lone_world(alone, monkeypatch):
    """The registry of path geometries starts again (renumbering every running slot's paths, re-laying the
    table) when it is full: at a limit of 1 that happens at every reset, with episodes running beside."""
    import world.pool

    monkeypatch.setattr(world.pool, "MAX_REGISTERED_PATHS", 1)
    pool = WorldPool(3)
    schedule = {0: [(1, 0)], 9: [(0, 1), (2, 2)], 1 + STEPS: [(1, 3)]}
    assert _pooled(pool, schedule) == alone


def test_a_dynamic_ego_in_a_pool_steps_as_in_a_lone_world():
    vehicle = VehicleParams()
    controls = Controls(drive_force_n=900.0, brake_force_n=0.0, steering_rad=0.01)
    expected = _alone(1, MockWorld(vehicle, DynamicEgo(vehicle)), controls)
    got = _pooled(WorldPool(3, vehicle, DynamicEgo(vehicle)), {0: [(2, 1)]}, controls)
    assert got == {1: expected}


def test_a_pooled_camera_draws_the_noise_a_lone_worlds_camera_draws():
    camera = CameraConfig(pixel_noise_px=2.0)
    world, pool = MockWorld(camera=camera), WorldPool(2, camera=camera)
    world.reset("crossing", 5, 0)
    pool.reset(1, "crossing", 5, 0)
    for _ in range(20):
        alone, pooled = world.observation("w"), pool.observation(1, "w")
        assert alone.camera is not None and alone.camera.detections and encode(alone) == encode(pooled)
        world.apply(_action(alone, world.road_map))
        pool.apply({1: _action(pooled, pool.road_map(1))})


def test_observation_arrays_carry_what_the_observations_carry():
    pool = WorldPool(4)
    pool.reset(1, "plain", 3, 7)
    pool.reset(3, "cut_in", 4, 8)
    pool.apply({slot: _action(pool.observation(slot, "w"), pool.road_map(slot)) for slot in (1, 3)})
    arrays = pool.observation_arrays([3, 1])
    for index, slot in enumerate([3, 1]):
        observation = pool.observation(slot, "w")
        rows = slice(arrays.agent_offsets[index], arrays.agent_offsets[index + 1])
        assert arrays.episode_id[index] == observation.episode_id and arrays.step[index] == observation.step == 1
        assert arrays.ego_xy_m[index].tolist() == [observation.ego.x_m, observation.ego.y_m]
        assert arrays.agents_track_id[rows].tolist() == [agent.track_id for agent in observation.agents]
        assert arrays.agents_xy_m[rows].tolist() == [[agent.x_m, agent.y_m] for agent in observation.agents]


def test_apply_arrays_steps_as_apply_does():
    by_action, by_arrays = WorldPool(2), WorldPool(2)
    for pool in (by_action, by_arrays):
        pool.reset(0, "lead_brake", 1, 0)
        pool.reset(1, "plain", 2, 1)
    for _ in range(5):
        actions = {slot: _action(by_action.observation(slot, "w"), by_action.road_map(slot)) for slot in (0, 1)}
        by_action.apply(actions)
        plans = np.stack([trajectory_array(actions[slot].trajectory_world) for slot in (0, 1)])
        by_arrays.apply_arrays([0, 1], plans, np.array([actions[0].dt_s, actions[1].dt_s]))
    for slot in (0, 1):
        assert encode(by_action.observation(slot, "w")) == encode(by_arrays.observation(slot, "w"))


def test_idle_and_bad_slots_are_refused_with_a_clear_error():
    pool = WorldPool(3)
    pool.reset(0, "plain", 0, 0)
    action = _action(pool.observation(0, "w"), pool.road_map(0))
    with pytest.raises(IdleSlotError, match="slot 1 is idle"):
        pool.observation(1, "w")
    with pytest.raises(IdleSlotError):
        pool.apply({0: action, 2: action})
    for bad in (-1, 3, True, "0", 1.0):
        with pytest.raises(IndexError, match="is not one of this pool's 0..2"):
            pool.reset(bad, "plain", 0, 0)  # type: ignore[arg-type]
    with pytest.raises(IndexError):
        pool.apply({7: action})
    with pytest.raises(ValueError, match="named twice"):
        pool.apply_arrays([0, 0], np.zeros((2, 12, 3)), np.full(2, 0.1))
    with pytest.raises(ValueError, match="trajectories_world"):
        pool.apply_arrays([0], np.zeros((1, 12, 2)), np.full(1, 0.1))
    with pytest.raises(ValueError, match="a pool has at least one slot"):
        WorldPool(0)
    assert pool.active.tolist() == [True, False, False] and not pool.done(0)
    pool.release(0)
    assert not pool.active.any()
    with pytest.raises(IdleSlotError):
        pool.episode_metrics(0)


def test_numpy_cos_and_sin_are_libms_here():
    """The pool computes the egos' cos and sin with numpy (tan, atan, atan2 and pow go through libm one by one,
    since numpy's SIMD versions differ); a numpy whose cos or sin differs from libm would break bit-identity."""
    values = np.random.default_rng(0).uniform(-50.0, 50.0, 20_000)
    assert np.cos(values).tolist() == [math.cos(v) for v in values.tolist()]
    assert np.sin(values).tolist() == [math.sin(v) for v in values.tolist()]
