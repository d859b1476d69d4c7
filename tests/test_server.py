"""The server over real Zenoh sessions on loopback: lockstep, streaming, many worlds, liveliness,
restarts, and typed refusals of bad input while good worlds keep being served."""

import json
import struct
import subprocess
import time

import pytest

from bcssn_sim.run.processes import constant_velocity_serve_command, start_server
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.session import open_session
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings
from unity_protocol import keys
from unity_protocol.codec import MAGIC, decode, encode
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import (
    Action,
    ErrorMessage,
    ServerInfo,
    WorldHello,
)
from world.probe import probe_map, probe_observation


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@pytest.fixture
def server(endpoint):
    settings = ServerSettings(listen=[endpoint], planner="constant-velocity")
    with Server(settings, make_planner("constant-velocity")) as running:
        yield running


def client(endpoint: str, world_id: str, **hello) -> WorldClient:
    return WorldClient(
        WorldHello(world_id=world_id, **hello), connect=[endpoint], query_timeout_s=5.0, reconnect_deadline_s=20.0
    )


def wait_until(condition, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


def test_lockstep_steps_return_actions_that_follow_the_plan(server, endpoint):
    with client(endpoint, "w1") as world:
        assert world.server_info.planner == "constant-velocity"
        world.send_map(probe_map("w1"))
        for step in range(5):
            action = world.step(probe_observation("w1", step))
            assert isinstance(action, Action) and action.step == step
            # constant velocity at 10 m/s: 1 m per 0.1 s, straight ahead, in the ego frame
            assert [round(w.x_m, 6) for w in action.trajectory_ego] == pytest.approx([1.0 * (i + 1) for i in range(12)])
            assert action.trajectory_world[0].x_m == pytest.approx(1.0 * step + 1.0)
            assert action.controls.brake_force_n == pytest.approx(0.0, abs=50.0)
        assert server.worlds.get("w1").steps == 5
    assert server.stats().steps_by_world == {"w1": 5}


def test_streaming_latest_observation_wins_and_actions_come_back(server, endpoint):
    with client(endpoint, "s1", mode="streaming") as world:
        world.send_map(probe_map("s1"))
        for step in range(3):
            world.publish(probe_observation("s1", step))
        assert wait_until(lambda: world.latest_action() is not None and world.latest_action().step == 2)


def test_two_worlds_are_served_at_once_in_shared_batches(server, endpoint):
    import threading

    errors: list[BaseException] = []

    def drive(world_id: str) -> None:
        try:
            with client(endpoint, world_id) as world:
                world.send_map(probe_map(world_id))
                for step in range(40):
                    assert world.step(probe_observation(world_id, step)).world_id == world_id
        except BaseException as exc:  # reported to the test thread below
            errors.append(exc)

    threads = [threading.Thread(target=drive, args=(f"pair-{i}",)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(60)
    assert not errors, errors
    assert sum(server.batch_sizes) == 80
    assert max(server.batch_sizes) == 2, "observations that arrive together must share one planner call"


def test_a_world_that_disconnects_is_forgotten(server, endpoint):
    world = client(endpoint, "leaver")
    world.connect()
    assert wait_until(lambda: "leaver" in server.worlds)
    world.close()
    assert wait_until(lambda: "leaver" not in server.worlds), "liveliness loss must free the world's state"


@pytest.mark.slow
def test_server_restarted_mid_run_and_the_world_carries_on(endpoint, tmp_path):
    def serve() -> subprocess.Popen:
        return start_server(constant_velocity_serve_command(endpoint))[0]

    first = serve()
    try:
        with client(endpoint, "survivor") as world:
            world.send_map(probe_map("survivor"))
            assert world.step(probe_observation("survivor", 0)).step == 0
            first.kill()
            first.wait()
            second = serve()
            try:
                # the new server knows neither the world nor its map: the client re-announces both
                assert world.step(probe_observation("survivor", 1)).step == 1
                assert world.step(probe_observation("survivor", 2)).step == 2
            finally:
                second.terminate()
                assert second.wait(20) == 0, "SIGTERM must shut the server down cleanly"
    finally:
        if first.poll() is None:
            first.kill()


def raw_frame(header: dict, tail: bytes = b"") -> bytes:
    text = json.dumps({"arrays": [], **header}).encode()
    return struct.pack("<4sI", MAGIC, len(text)) + text + tail


def bad_messages(world_id: str) -> dict[ErrorCode, bytes]:
    good = json.loads(encode(probe_observation(world_id, 0))[8:].decode())
    nan_body = dict(good["body"], sim_time_s=float("nan"))
    old = dict(good["body"], protocol_version="0.3.0")
    missing = {k: v for k, v in good["body"].items() if k != "ego"}
    return {
        ErrorCode.MALFORMED: b"definitely not a message",
        ErrorCode.OVERSIZED: encode(probe_observation(world_id, 0)) + b"\x00" * 70_000,
        ErrorCode.VERSION_MISMATCH: raw_frame({"type": "observation", "body": old}),
        ErrorCode.NON_FINITE: raw_frame({"type": "observation", "body": nan_body}),
        ErrorCode.INVALID: raw_frame({"type": "observation", "body": missing}),
    }


def test_every_bad_message_gets_its_typed_error_while_a_good_world_is_served(endpoint):
    settings = ServerSettings(listen=[endpoint], planner="constant-velocity", max_message_bytes=64_000)
    with Server(settings, make_planner("constant-velocity")) as server:
        with client(endpoint, "good") as good, client(endpoint, "bad") as bad:
            good.send_map(probe_map("good"))
            bad.send_map(probe_map("bad"))
            session = open_session("client", connect=[endpoint])
            errors_seen: list[ErrorMessage] = []
            sub = session.declare_subscriber(
                keys.error("bad"), lambda s: errors_seen.append(decode(s.payload.to_bytes()))
            )
            try:
                for step, (code, payload) in enumerate(bad_messages("bad").items()):
                    replies = [
                        r.ok.payload.to_bytes()
                        for r in session.get(keys.step("bad"), payload=payload, timeout=5)
                        if r.ok is not None
                    ]
                    assert len(replies) == 1
                    reply = decode(replies[0])
                    assert isinstance(reply, ErrorMessage) and reply.code == code, reply
                    assert good.step(probe_observation("good", step)).step == step  # the good world is unaffected
                # streaming puts are refused on the error key too
                session.put(keys.observation("bad"), b"garbage")
                assert wait_until(
                    lambda: any(e.code == ErrorCode.MALFORMED for e in errors_seen[len(bad_messages("bad")) :])
                )
                # wrong world id in the body, observation before hello, unknown map
                with pytest.raises(ProtocolError) as caught:
                    bad.step(probe_observation("good", 0))
                assert caught.value.code == ErrorCode.INVALID and caught.value.field == "world_id"
                with pytest.raises(ProtocolError) as caught:
                    bad.step(probe_observation("bad", 0, episode_id=9))
                assert caught.value.code == ErrorCode.NO_MAP
                payload = encode(probe_observation("stranger", 0))
                replies = session.get(keys.step("stranger"), payload=payload, timeout=5)
                replies = [decode(r.ok.payload.to_bytes()) for r in replies]
                assert replies[0].code == ErrorCode.UNKNOWN_WORLD
                assert wait_until(lambda: len(errors_seen) >= len(bad_messages("bad")) + 3)
                assert {e.code for e in errors_seen} >= set(bad_messages("bad"))
            finally:
                sub.undeclare()
                session.close()
            assert good.step(probe_observation("good", 99)).step == 99
            assert server.worlds.get("bad").errors >= 7


def test_a_major_version_mismatch_is_refused_at_the_handshake(server, endpoint):
    with pytest.raises(ProtocolError) as caught:
        client(endpoint, "future", protocol_version="2.0.0").connect()
    assert caught.value.code == ErrorCode.VERSION_MISMATCH


def test_server_info_answers_without_a_hello(server, endpoint):
    session = open_session("client", connect=[endpoint])
    try:
        replies = [decode(r.ok.payload.to_bytes()) for r in session.get(keys.SERVER_INFO, timeout=5) if r.ok]
    finally:
        session.close()
    assert isinstance(replies[0], ServerInfo) and "lockstep" in replies[0].capabilities
