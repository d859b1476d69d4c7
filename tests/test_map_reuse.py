"""Map reuse between episodes (protocol 1.2): a world that sends a map with its content digest sends later
episodes on the same roads as a reference, the server plans them on the map it kept, and a reference the
server does not have is refused with no_map and answered by the whole map."""

import hashlib
import json

import pytest

from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings
from unity_protocol import keys
from unity_protocol.codec import decode, encode, map_content_hash
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.fuzz import frame
from unity_protocol.golden import GOLDEN_DIR, MAP_HASH_VECTOR, map_hash_vector
from unity_protocol.messages import Action, MapMessage, WorldHello
from world.probe import probe_map, probe_observation
from world.sim import MockWorld


@pytest.fixture
def server():
    endpoint = free_endpoint()
    settings = ServerSettings(listen=[endpoint], planner="constant-velocity")
    with Server(settings, make_planner("constant-velocity")) as running:
        yield running, endpoint


def hashed(world_id: str, episode_id: int) -> MapMessage:
    message = probe_map(world_id, episode_id)
    return message.model_copy(update={"map_hash": map_content_hash(message)})


def test_the_digest_covers_the_roads_not_the_ids():
    a, b = probe_map("w", 0), probe_map("other", 7).model_copy(update={"scenario": "x", "seed": 3})
    assert map_content_hash(a) == map_content_hash(b)
    moved = a.model_copy(update={"route": []})
    assert map_content_hash(moved) != map_content_hash(a)


def test_a_reference_carries_no_roads():
    with pytest.raises(ProtocolError) as refused:
        decode(encode(probe_map("w").model_copy(update={"same_map_as": "0" * 32})))
    assert refused.value.code == ErrorCode.INVALID


def test_a_second_episode_on_the_same_roads_is_sent_as_a_reference_and_planned_on_the_kept_map(server):
    running, endpoint = server
    with WorldClient(WorldHello(world_id="w"), connect=[endpoint], reconnect_deadline_s=20.0) as client:
        assert "map-reuse" in client.server_info.capabilities
        client.send_map(hashed("w", 0))
        assert isinstance(client.step(probe_observation("w", 0, episode_id=0)), Action)
        assert client._map_on_wire(hashed("w", 1)).same_map_as == hashed("w", 1).map_hash  # what goes next
        client.send_map(hashed("w", 1))
        action = client.step(probe_observation("w", 0, episode_id=1))
        assert action.episode_id == 1
        state = running.worlds.get("w")
        assert state.road_maps[1] is state.road_maps[0]  # one decoded map for both episodes


def test_a_reference_the_server_forgot_is_refused_and_the_whole_map_follows(server):
    running, endpoint = server
    with WorldClient(WorldHello(world_id="w"), connect=[endpoint], reconnect_deadline_s=20.0) as client:
        client.send_map(hashed("w", 0))
        running.worlds.get("w").hashed_maps.clear()  # as if evicted
        reference = client._map_on_wire(hashed("w", 1))
        with pytest.raises(ProtocolError) as refused:
            client._request("map", reference, type(client.server_info))
        assert (refused.value.code, refused.value.field) == (ErrorCode.NO_MAP, "same_map_as")
        client.send_map(hashed("w", 1))  # the reference is refused again; the client sends the whole map
        assert client.step(probe_observation("w", 0, episode_id=1)).episode_id == 1
        assert running.worlds.get("w").road_maps[1].lane_ids == ("a",)


def test_the_mock_world_sends_its_town_whole_once_per_world(server):
    running, endpoint = server
    world = MockWorld()
    with WorldClient(WorldHello(world_id="w"), connect=[endpoint], reconnect_deadline_s=20.0) as client:
        for episode_id in range(3):
            world.reset("plain", episode_id, episode_id)
            sent = client._map_on_wire(world.map_message("w"))
            assert (sent.same_map_as is None) == (episode_id == 0)
            client.send_map(world.map_message("w"))
        maps = running.worlds.get("w").road_maps
        assert maps[1] is maps[2]


def test_worlds_on_one_town_share_one_verified_map_and_a_false_digest_is_refused(server):
    running, endpoint = server
    with (
        WorldClient(WorldHello(world_id="a"), connect=[endpoint], reconnect_deadline_s=20.0) as a,
        WorldClient(WorldHello(world_id="b"), connect=[endpoint], reconnect_deadline_s=20.0) as b,
    ):
        a.send_map(hashed("a", 0))
        b.send_map(hashed("b", 0))
        assert running.worlds.get("a").road_maps[0] is running.worlds.get("b").road_maps[0]
        false = probe_map("b", 1).model_copy(update={"map_hash": "f" * 32})
        with pytest.raises(ProtocolError) as refused:
            b.send_map(false)
        assert (refused.value.code, refused.value.field) == (ErrorCode.INVALID, "map_hash")


def test_the_map_hash_vector_is_the_digest_of_its_canonical_text_and_what_the_code_writes():
    vector = json.loads((GOLDEN_DIR / MAP_HASH_VECTOR).read_text())
    assert vector == json.loads(json.dumps(map_hash_vector()))
    assert hashlib.blake2b(vector["canonical_text"].encode(), digest_size=16).hexdigest() == vector["map_hash"]
    assert '"successors":[],"speed_limit_mps":13.9' in vector["canonical_text"]  # defaults the sender left out


def test_a_map_written_by_hand_without_default_fields_is_accepted_with_the_vectors_digest(server):
    """What a world written from the contract alone sends: its own JSON, default fields left out."""
    running, endpoint = server
    vector = json.loads((GOLDEN_DIR / MAP_HASH_VECTOR).read_text())
    body = {"protocol_version": "1.2.0", "world_id": "hand", "episode_id": 0, **vector["map"]}
    payload = frame({"type": "map", "body": {**body, "map_hash": vector["map_hash"]}, "arrays": []})
    with WorldClient(WorldHello(world_id="hand"), connect=[endpoint], reconnect_deadline_s=20.0) as world:
        assert world.server_id is not None
        answers = [
            decode(r.ok.payload.to_bytes())
            for r in world._require_session().get(keys.map_("hand", world.server_id), payload=payload, timeout=5.0)
            if r.ok is not None
        ]
        assert [type(a).__name__ for a in answers] == ["ServerInfo"], answers
        assert running.worlds.get("hand").hashed_maps.get(vector["map_hash"]) is not None
