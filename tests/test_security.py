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
from unity_protocol.codec import encode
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
    config = client_config([endpoint], files["server"].parent / "pki" / "ca-cert.pem", "A", "wrong-password")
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
