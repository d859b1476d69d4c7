"""Zenoh's own TLS, user/password and ACL, as ``bcssn-sim secure-setup`` writes them, on loopback with a
throwaway PKI made in the test: without credentials nothing is answered; world A's credentials run A's
episode and cannot reach world B."""

import shutil

import pytest
import zenoh

from bridge.client import ServerUnavailable, WorldClient
from bridge.endpoints import free_endpoint
from bridge.session import open_session
from model.planners.registry import make_planner
from server.security import client_config, write_secure_setup
from server.server import Server
from server.settings import ServerSettings
from tests.test_server import wait_until
from unity_protocol import keys
from unity_protocol.codec import decode, encode
from unity_protocol.golden import golden_messages
from unity_protocol.messages import WorldHello
from world.probe import probe_map, probe_observation

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is needed for the throwaway PKI")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    endpoint = free_endpoint().replace("tcp/", "tls/")
    out = tmp_path_factory.mktemp("secure")
    files = write_secure_setup(out, ["A", "B"], endpoint)
    server = Server(
        ServerSettings(planner="constant-velocity", zenoh_config=files["server"]), make_planner("constant-velocity")
    ).start()
    yield endpoint, files, server
    server.stop()


def world(files, config: str, world_id: str) -> WorldClient:
    return WorldClient(
        WorldHello(world_id=world_id), zenoh_config=files[config], query_timeout_s=2.0, reconnect_deadline_s=3.0
    )


def test_world_a_runs_its_episode_over_tls_with_its_credentials(setup):
    _, files, server = setup
    with world(files, "A", "A") as client:
        client.send_map(probe_map("A"))
        for step in range(5):
            assert client.step(probe_observation("A", step)).step == step
    assert server.stats().steps_by_world["A"] == 5


@pytest.mark.slow
def test_without_credentials_no_session_opens_and_no_hello_is_answered(setup, tmp_path):
    endpoint, files, _ = setup
    anonymous = tmp_path / "anonymous.json5"
    config = client_config([endpoint], files["ca"], "A", "wrong-password")
    anonymous.write_text(__import__("json").dumps(config))
    with pytest.raises(ServerUnavailable):
        world({"x": anonymous}, "x", "A").connect()
    with pytest.raises(zenoh.ZError):  # plain tcp to the TLS port: no session at all
        open_session("client", connect=[endpoint.replace("tls/", "tcp/")]).close()


@pytest.mark.slow
def test_world_a_credentials_cannot_step_or_steer_world_b(setup):
    _, files, server = setup
    with world(files, "B", "B") as victim:
        victim.send_map(probe_map("B"))
        with pytest.raises(ServerUnavailable):  # A's hello for B never reaches the server
            world(files, "A", "B").connect()
        session = open_session("client", config_file=files["A"])
        try:
            nothing = list(
                session.get(keys.step("B", server.server_id), payload=encode(probe_observation("B", 0)), timeout=2.0)
            )
            assert [r for r in nothing if r.ok is not None] == []
            forged = golden_messages()["action"].model_copy(update={"world_id": "B"})
            session.put(keys.action("B"), encode(forged))  # dropped by the router: B never sees it
            assert not wait_until(lambda: victim.latest_action() is not None, timeout_s=1.0)
        finally:
            session.close()
        assert victim.step(probe_observation("B", 0)).step == 0
    assert server.stats().steps_by_world.get("B") == 1


def test_world_a_cannot_say_hello_for_b_and_learns_nothing_of_b(setup):
    """A's credentials may query server/**: a hello for B there is refused, the same way whether B is live or
    not, registers nothing, and B's own hello works."""
    _, files, server = setup
    hello_b = encode(WorldHello(world_id="B", instance_id="forged"))
    info_keys = [keys.SERVER_INFO, keys.server_info(server.server_id)]

    def answers(session) -> list:
        refusals = [
            (type(m).__name__, getattr(m, "code", None), getattr(m, "message", None))
            for key in info_keys
            for m in (decode(r.ok.payload.to_bytes()) for r in session.get(key, payload=hello_b, timeout=2) if r.ok)
        ]
        infos = [decode(r.ok.payload.to_bytes()) for r in session.get(info_keys[1], timeout=2) if r.ok]
        return refusals + [(type(m).__name__, m.worlds, tuple(m.capabilities)) for m in infos]

    session = open_session("client", config_file=files["A"])
    try:
        before = answers(session)
        assert [kind for kind, _, _ in before] == ["ErrorMessage"] * len(info_keys) + ["ServerInfo"], before
        assert "B" not in server.worlds
        with world(files, "B", "B") as victim:  # B's own hello
            victim.send_map(probe_map("B"))
            assert victim.step(probe_observation("B", 0)).step == 0
            assert answers(session) == before  # nothing tells A that B is live now
            assert server.worlds.get("B").hello.instance_id != "forged"
    finally:
        session.close()


def test_unscoped_hello_is_refused_under_an_acl(setup):
    _, files, _ = setup
    settings = ServerSettings(planner="constant-velocity", zenoh_config=files["server"], unscoped_hello=True)
    with pytest.raises(ValueError, match="ACL"):
        Server(settings, make_planner("constant-velocity")).start()


def test_secure_setup_hands_worlds_no_ca_key_and_no_absolute_paths(setup):
    _, files, _ = setup
    world_dir, server_dir = files["A"].parent, files["server"].parent
    assert world_dir != server_dir and sorted(p.name for p in world_dir.iterdir()) == ["world-A.json5", "world-B.json5"]
    for directory in (world_dir, server_dir):
        assert not any("ca-key" in p.name for p in directory.iterdir())
    text = files["A"].read_text()
    assert str(files["A"].parent.parent) not in text and "ca-key" not in text
    assert str(server_dir) not in files["server"].read_text()  # relative to the file: the folder can move


@pytest.mark.parametrize("world_id", ["a:b", "bcssn-server"])
def test_secure_setup_rejects_world_ids_that_cannot_be_users(tmp_path, world_id):
    with pytest.raises(ValueError, match="user name"):
        write_secure_setup(tmp_path, ["A", world_id], "tls/127.0.0.1:7447")
