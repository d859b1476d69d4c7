"""Protocol 1.4's pool batches: the codec (world by world, columns as arrays, bounded) and a real server over Zenoh
(127.0.0.1, free ports): answers equal to the per-world path's, refusals confined to their world, whole-batch
refusals typed, and a pool's eval outcomes equal to per-world threads'."""

import json
import struct

import numpy as np
import pytest
from local_server import serve

from bcssn_sim.run.worlds import (
    ClientOptions,
    agent_columns_of,
    collecting_report,
    pool_observations,
    range_source,
    serve_pool,
    serve_worlds,
    world_hellos,
)
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.pool_client import PoolClient, actions_of, observation_batch
from unity_protocol import keys
from unity_protocol.codec import (
    PREAMBLE,
    decode,
    decode_batch_reply,
    decode_observation_batch,
    encode,
    peek_header,
)
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.golden import BATCH_GOLDEN_DIR, batch_golden_messages
from unity_protocol.messages import MAX_BATCH_WORLDS, Action, ActionBatch, ErrorMessage, Observation, WorldHello
from world.pool import WorldPool
from world.sim import MockWorld


def _observations(count: int, prefix: str, step: int = 0) -> list[Observation]:
    """Observations of ``count`` mock worlds (crossing and cut-in episodes: agents around the ego)."""
    observations = []
    for k in range(count):
        world = MockWorld()
        world.reset(("cut_in", "crossing", "fast_follower")[k % 3], k, episode_id=0)
        for _ in range(step):
            world.apply(_hold(world.observation("x")))
        observations.append(world.observation(f"{prefix}-{k}"))
    return observations


def _hold(observation: Observation) -> Action:
    """Any valid action: the waypoints straight ahead at the current speed (only moves the test's worlds)."""
    from model.planners.registry import make_planner
    from world.loop import plan_action
    from world.sim import town

    return plan_action(make_planner("constant-velocity"), observation, town().road_map(()))


def _frame(header: dict, tail: bytes = b"", spelled: tuple[bytes, bytes] = (b"", b"")) -> bytes:
    """The message of ``header`` and ``tail``; ``spelled``: (a JSON string of the header, the bytes it becomes)."""
    text = json.dumps(header, separators=(",", ":")).encode()
    if spelled[0]:
        text = text.replace(spelled[0], spelled[1])
    return PREAMBLE.pack(b"BCSN", len(text)) + text + tail


# the codec ------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(batch_golden_messages()))
def test_batch_golden_vectors_are_what_the_encoder_writes_and_decode_back(name):
    message = batch_golden_messages()[name]
    data = (BATCH_GOLDEN_DIR / f"{name}.bin").read_bytes()
    assert encode(message) == data, "run `bcssn-sim protocol golden` if the batch contract changed on purpose"
    if name == "action_batch":
        reply = decode_batch_reply(data)
        assert isinstance(reply, ActionBatch) and encode(reply) == data
        planned, refused = actions_of(reply)
        assert isinstance(planned, Action) and planned.trajectory_world[3].x_m == 2 * 0.75 * 4
        assert isinstance(refused, ProtocolError) and refused.code == ErrorCode.NO_MAP
    else:
        batch = decode_observation_batch(data)
        assert [w.world_id for w in batch.worlds] == ["pool-0", "pool-1"]  # type: ignore[union-attr]
        assert batch.agent_rows == [slice(0, 2), slice(2, 2)]
        assert batch.agent_boxes[1].tolist() == [12.0, 8.0, 1.5, 0.75, 0.75, 0.0, 0.0]


def test_the_agents_travel_as_float64_columns_equal_to_the_observations_numbers():
    observations = _observations(3, "p")
    data = encode(observation_batch("p", observations))
    header = peek_header(data)
    assert [a["dtype"] for a in header["arrays"]] == ["float64", "int32", "uint8"]
    assert all("agents" not in world for world in header["body"]["worlds"])
    batch = decode_observation_batch(data)
    for slot, obs in enumerate(observations):
        rows = batch.agent_boxes[batch.agent_rows[slot]]
        assert rows[:, 0].tolist() == [a.x_m for a in obs.agents]  # exact: no float32 on the way
        assert batch.agent_track_ids[batch.agent_rows[slot]].tolist() == [a.track_id for a in obs.agents]


def _batch_body(observations: list[Observation]) -> tuple[dict, list[np.ndarray]]:
    message = observation_batch("p", observations)
    header = peek_header(encode(message))
    arrays = [message.agent_boxes, message.agent_track_ids, message.agent_labels]
    return header, arrays


def _encode_raw(header: dict, arrays: list[np.ndarray], spelled: tuple[bytes, bytes] = (b"", b"")) -> bytes:
    offset, table = 0, []
    for array, entry in zip(arrays, header["arrays"], strict=True):
        table.append({**entry, "shape": list(array.shape), "offset": offset, "nbytes": array.nbytes})
        offset += array.nbytes
    return _frame({**header, "arrays": table}, b"".join(a.tobytes() for a in arrays), spelled)


def test_a_malformed_world_is_refused_alone_and_the_others_decode():
    observations = _observations(4, "p")
    header, arrays = _batch_body(observations)
    boxes = arrays[0].copy()
    first_of_world_1 = len(observations[0].agents)
    boxes[first_of_world_1, 5] = np.nan  # world 1: a NaN agent speed
    boxes[first_of_world_1 + len(observations[1].agents), 3] = 0.0  # world 2: an agent of length 0
    header["body"]["worlds"][3]["ego"]["x_m"] = 1e300  # world 3: an ego outside the world
    batch = decode_observation_batch(_encode_raw(header, [boxes, *arrays[1:]]))
    assert batch.worlds[0].world_id == "p-0"  # type: ignore[union-attr]
    refused = {i: w for i, w in enumerate(batch.worlds) if isinstance(w, ProtocolError)}
    assert {i: (w.code, w.field) for i, w in refused.items()} == {
        1: (ErrorCode.NON_FINITE, "worlds.1.agents.vx_mps"),
        2: (ErrorCode.INVALID, "worlds.2.agents.length_m"),
        3: (ErrorCode.INVALID, "worlds.3.ego.x_m"),
    }
    assert refused[3].header == {"body": header["body"]["worlds"][3]}  # what the refusal names the world by


@pytest.mark.parametrize(
    ("change", "code", "field"),
    [
        (lambda body: body.update(worlds=[]), ErrorCode.INVALID, "worlds"),
        (lambda body: body.update(worlds=body["worlds"] * (MAX_BATCH_WORLDS + 1)), ErrorCode.INVALID, "worlds"),
        (lambda body: body["worlds"][0].update(agent_count=1), ErrorCode.INVALID, "agent_boxes"),
        (lambda body: body["worlds"][0].update(agent_count=513), ErrorCode.INVALID, "worlds.0.agent_count"),
        (lambda body: body["worlds"][0].update(agent_count=True), ErrorCode.INVALID, "worlds.0.agent_count"),
        (lambda body: body.update(pool_id="a/b"), ErrorCode.INVALID, "pool_id"),
        (lambda body: body.update(agents=[]), ErrorCode.INVALID, "agents"),
        (lambda body: body.update(protocol_version="2.0.0"), ErrorCode.VERSION_MISMATCH, "protocol_version"),
    ],
)
def test_what_spoils_the_whole_batch_is_a_typed_refusal(change, code, field):
    header, arrays = _batch_body(_observations(2, "p"))
    change(header["body"])
    with pytest.raises(ProtocolError) as refused:
        decode_observation_batch(_encode_raw(header, arrays))
    assert (refused.value.code, refused.value.field) == (code, field)


def test_a_5000_digit_number_and_an_oversize_batch_are_refused_typed():
    header, arrays = _batch_body(_observations(1, "p"))
    header["body"]["worlds"][0]["step"] = "DIGITS"
    data = _encode_raw(header, arrays, (b'"DIGITS"', b"9" * 5000))
    with pytest.raises(ProtocolError) as digits:
        decode_observation_batch(data)
    assert digits.value.code == ErrorCode.INVALID
    with pytest.raises(ProtocolError) as oversize:
        decode_observation_batch(data, max_bytes=len(data) - 1)
    assert oversize.value.code == ErrorCode.OVERSIZED


def test_float64_is_not_taken_where_the_wire_has_float32():
    observation = _observations(1, "p")[0].model_copy(update={"raster": np.zeros((224, 224, 5), np.float32)})
    data = bytearray(encode(observation))
    header = peek_header(bytes(data))
    header["arrays"][0].update(dtype="float64", shape=[224, 224, 5], nbytes=224 * 224 * 5 * 8)
    text = json.dumps(header).encode()
    forged = struct.pack("<4sI", b"BCSN", len(text)) + text + np.zeros((224, 224, 5)).tobytes()
    with pytest.raises(ProtocolError) as refused:
        decode(forged)
    assert (refused.value.code, refused.value.field) == (ErrorCode.INVALID, "raster")


# a real server ----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def server_endpoint():
    endpoint = free_endpoint()
    with serve(endpoint, "expert") as server:
        yield server, endpoint


def _connected(endpoint: str, world_id: str, pool_id: str | None) -> WorldClient:
    client = WorldClient(WorldHello(world_id=world_id, pool_id=pool_id), connect=[endpoint], reconnect_deadline_s=20)
    client.connect()
    world = MockWorld()
    world.reset("cut_in", 0, episode_id=0)
    client.send_map(world.map_message(world_id))
    return client


def test_a_batch_is_answered_with_the_actions_the_per_world_steps_get(server_endpoint):
    server, endpoint = server_endpoint
    pool = [_connected(endpoint, f"eq-p-{k}", "eq-pool") for k in range(3)]
    alone = [_connected(endpoint, f"eq-s-{k}", None) for k in range(3)]
    try:
        pool_client = PoolClient("eq-pool", pool)
        for step in (0, 3):
            observations = _observations(3, "eq-p", step)
            answers = pool_client.step(dict(enumerate(observations)))
            for k, client in enumerate(alone):
                expected = client.step(observations[k].model_copy(update={"world_id": client.world_id}))
                got = answers[k]
                assert isinstance(got, Action)
                assert got.trajectory_world == expected.trajectory_world
                assert got.trajectory_ego == expected.trajectory_ego
                assert got.controls == expected.controls  # the controller memory went the same way too
        assert pool_client.batches == 2 and pool_client.alone == 0
    finally:
        for client in pool + alone:
            client.close()


def test_a_world_outside_the_pool_is_refused_for_that_world_and_the_others_are_planned(server_endpoint):
    server, endpoint = server_endpoint
    mine = [_connected(endpoint, f"acl-p-{k}", "acl-pool") for k in range(2)]
    other = _connected(endpoint, "acl-other", "other-pool")  # said hello on its own keys, for another pool
    solo = _connected(endpoint, "acl-solo", None)
    try:
        observations = _observations(2, "acl-p") + [
            _observations(1, "acl-other")[0].model_copy(update={"world_id": "acl-other"}),
            _observations(1, "acl-solo")[0].model_copy(update={"world_id": "acl-solo"}),
        ]
        data = encode(observation_batch("acl-pool", observations))
        reply = decode_batch_reply(mine[0].query(keys.batch("acl-pool", server.server_id), data, 10.0) or b"")
        assert isinstance(reply, ActionBatch)
        answers = actions_of(reply)
        assert [isinstance(a, Action) for a in answers] == [True, True, False, False]
        for refused in answers[2:]:
            assert isinstance(refused, ProtocolError) and refused.code == ErrorCode.INVALID
            assert "is not in pool 'acl-pool'" in refused.message
        assert not other.errors and not solo.errors  # nothing was put on the other worlds' error keys
        assert other.step(observations[2]).world_id == "acl-other"  # and they still step on their own
    finally:
        for client in [*mine, other, solo]:
            client.close()


def test_bad_batches_are_refused_typed_and_the_server_keeps_serving(server_endpoint):
    server, endpoint = server_endpoint
    pool = [_connected(endpoint, f"bad-p-{k}", "bad-pool") for k in range(2)]
    key = keys.batch("bad-pool", server.server_id)
    try:
        observations = _observations(2, "bad-p")
        header, arrays = _batch_body(observations)
        header["body"]["pool_id"] = "bad-pool"
        boxes = arrays[0].copy()
        boxes[0, 0] = np.inf  # world 0's first agent
        reply = decode_batch_reply(pool[0].query(key, _encode_raw(header, [boxes, *arrays[1:]]), 10.0) or b"")
        assert isinstance(reply, ActionBatch)
        assert reply.worlds[0].error is not None and reply.worlds[0].error.code == ErrorCode.NON_FINITE
        assert reply.worlds[0].world_id == "bad-p-0" and reply.worlds[1].error is None
        header["body"]["worlds"][1]["episode_id"] = "DIGITS"
        digits = _encode_raw(header, arrays, (b'"DIGITS"', b"7" * 5000))
        valid = encode(observation_batch("bad-pool", observations))
        huge = valid + b"\0" * (server.settings.max_message_bytes - len(valid) + 1000)  # under Zenoh's own cap
        for payload, code in ((digits, ErrorCode.INVALID), (b"BCSN", ErrorCode.MALFORMED), (huge, ErrorCode.OVERSIZED)):
            refusal = decode_batch_reply(pool[0].query(key, payload, 10.0) or b"")
            assert isinstance(refusal, ErrorMessage) and refusal.code == code
        answers = PoolClient("bad-pool", pool).step(dict(enumerate(observations)))
        assert all(isinstance(a, Action) for a in answers.values())  # still serving
    finally:
        for client in pool:
            client.close()


def test_a_pools_batch_from_its_arrays_is_the_batch_of_its_observations():
    pool = WorldPool(4)
    for slot in range(4):
        pool.reset(slot, ("cut_in", "crossing", "fast_follower", "lead_brake")[slot], slot, episode_id=slot)
    for _ in range(30):  # collisions and agents moved on the way
        slots = [0, 2, 3, 1]
        ids = [f"w-{s}" for s in slots]
        arrays = pool.observation_arrays(slots)
        made = pool_observations(arrays, ids)
        full = [pool.observation(slot, world_id) for slot, world_id in zip(slots, ids, strict=True)]
        assert made == [observation.model_copy(update={"agents": []}) for observation in full]
        pooled = observation_batch("p", made, agent_columns_of(arrays))
        assert encode(pooled) == encode(observation_batch("p", full))
        pool.apply({slot: _hold(observation) for slot, observation in zip(slots, full, strict=True)})


def test_a_pool_runs_the_same_episodes_as_per_world_threads(server_endpoint):
    _, endpoint = server_endpoint
    options = ClientOptions(connect=[endpoint], retry_deadline_s=30)
    outcomes = {}
    for mode in ("pool", "threads"):
        report, done, failed = collecting_report(False, 5)
        hellos = world_hellos(f"same-{mode}", 3, WorldHello(world_id="unset"), pool=mode == "pool")
        if mode == "pool":
            serve_pool(hellos, options, WorldPool(len(hellos)), "all", 7, range_source(5), report)
        else:
            serve_worlds(hellos, options, MockWorld, "all", 7, range_source(5), report)
        assert not failed
        outcomes[mode] = sorted(
            (m.episode_id, m.steps, m.miles, sorted(m.collisions.items()), json.dumps(m.model_dump()["driving"]))
            for m in done
        )
    assert outcomes["pool"] == outcomes["threads"]
    assert [episode for episode, *_ in outcomes["pool"]] == [0, 1, 2, 3, 4]
    assert all(driving != "null" for *_, driving in outcomes["pool"])  # the driving terms are compared too
