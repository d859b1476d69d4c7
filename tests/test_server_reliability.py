"""A server that many worlds can trust: input that once killed the planning loop, worlds that come and go
mid-step, world ids claimed twice, worlds without liveliness tokens, versions both ways. Each case runs
against a real server over Zenoh with a well-behaved world stepping beside it."""

import json
import struct
import time

import pytest
import zenoh

from bridge.client import WorldClient, discover_servers
from bridge.endpoints import free_endpoint
from bridge.session import SharedSession, open_session
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings
from tests.test_server import wait_until
from unity_protocol import keys
from unity_protocol.codec import MAGIC, decode, encode
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import Action, ErrorMessage, ServerInfo, WorldHello
from world.probe import probe_map, probe_observation


def raw(header: object) -> bytes:
    text = header if isinstance(header, bytes) else json.dumps(header).encode()
    return struct.pack("<4sI", MAGIC, len(text)) + text


def deep(levels: int) -> bytes:
    return b'{"type": "hello", "body": ' + b"[" * levels + b"]" * levels + b', "arrays": []}'


def huge_integer(digits: int) -> bytes:
    return (
        b'{"type": "hello", "body": {"protocol_version": "1.1.0", "world_id": "x", "n": '
        + b"7" * digits
        + b'}, "arrays": []}'
    )


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


def start(endpoint: str, **settings) -> Server:
    return Server(
        ServerSettings(listen=[endpoint], planner="constant-velocity", **settings), make_planner("constant-velocity")
    ).start()


@pytest.fixture
def server(endpoint):
    running = start(endpoint, batch_window_ms=200.0)  # a wide window: events sent together share one batch
    yield running
    running.stop()


@pytest.fixture
def good(server, endpoint):
    """A well-behaved world beside the misbehaving one; ``check(step)`` fails if the server stopped serving."""
    world = WorldClient(WorldHello(world_id="good"), connect=[endpoint], reconnect_deadline_s=20.0)
    world.connect()
    world.send_map(probe_map("good"))
    yield world
    world.close()


@pytest.fixture
def raw_session(server, endpoint):
    session = open_session("client", connect=[endpoint])
    yield session
    session.close()


def replies(session, key: str, payload: bytes | None = None, timeout_s: float = 5.0) -> list:
    return [
        decode(r.ok.payload.to_bytes())
        for r in session.get(key, payload=payload, timeout=timeout_s)
        if r.ok is not None
    ]


def assert_serving(server: Server, good: WorldClient, step: int) -> None:
    assert server.failure is None and server._thread is not None and server._thread.is_alive()
    assert good.step(probe_observation("good", step)).step == step


@pytest.mark.parametrize(
    "payload",
    [
        deep(1000),
        deep(100_000),
        huge_integer(5000),
        raw(b'{"type": "hello", "body": {"protocol_version": 1e400}, "arrays": []}'),
    ],
)
@pytest.mark.slow
def test_hostile_headers_on_server_info_are_refused_and_the_loop_lives(server, good, raw_session, payload):
    for key in (keys.SERVER_INFO, keys.hello("victim"), keys.step("good")):
        answer = replies(raw_session, key, raw(payload) if not payload.startswith(MAGIC) else payload)
        assert len(answer) == 1 and isinstance(answer[0], ErrorMessage), answer
        assert answer[0].code in (
            ErrorCode.MALFORMED,
            ErrorCode.INVALID,
            ErrorCode.NON_FINITE,
            ErrorCode.VERSION_MISMATCH,
        ), answer[0]
        assert len(answer[0].message) <= 300
    assert_serving(server, good, 1)


def test_a_hello_in_the_same_batch_as_the_worlds_pending_step(server, good, raw_session):
    hello = WorldHello(world_id="again", instance_id="one")
    assert isinstance(replies(raw_session, keys.hello("again"), encode(hello))[0], ServerInfo)
    replies(raw_session, keys.map_("again"), encode(probe_map("again")))
    # the step and a re-announcement arrive within one batch window: the hello drops the world's maps
    step = raw_session.get(keys.step("again"), payload=encode(probe_observation("again", 0)), timeout=5)
    time.sleep(0.05)  # inside the 200 ms window the step opened: it comes first in the batch, the hello after
    rehello = raw_session.get(keys.hello("again"), payload=encode(hello), timeout=5)
    answers = [decode(r.ok.payload.to_bytes()) for r in step if r.ok is not None]
    assert [type(a) for a in answers] == [Action], answers
    assert isinstance([decode(r.ok.payload.to_bytes()) for r in rehello][0], ServerInfo)
    assert_serving(server, good, 1)
    # after the re-announcement the world has no map any more, and is told so
    refused = replies(raw_session, keys.step("again"), encode(probe_observation("again", 1)))[0]
    assert isinstance(refused, ErrorMessage) and refused.code == ErrorCode.NO_MAP
    assert (refused.episode_id, refused.step, refused.key) == (0, 1, keys.step("again"))


def test_a_liveliness_token_that_vanishes_while_its_step_is_pending(server, good, endpoint):
    session = open_session("client", connect=[endpoint])
    try:
        token = session.liveliness().declare_token(keys.alive("leaving"))
        assert isinstance(
            replies(session, keys.hello("leaving"), encode(WorldHello(world_id="leaving")))[0], ServerInfo
        )
        replies(session, keys.map_("leaving"), encode(probe_map("leaving")))
        step = session.get(keys.step("leaving"), payload=encode(probe_observation("leaving", 0)), timeout=5)
        token.undeclare()  # a Unity player stopped mid-step
        list(step)
    finally:
        session.close()
    assert_serving(server, good, 1)
    assert wait_until(lambda: "leaving" not in server.worlds)


def test_a_second_session_cannot_claim_a_live_world_id(server, good, endpoint, raw_session):
    intruder = WorldHello(world_id="good", world_name="intruder", vehicle={"mass_kg": 40000.0})
    refused = replies(raw_session, keys.hello("good"), encode(intruder))[0]
    assert isinstance(refused, ErrorMessage) and refused.code == ErrorCode.WORLD_EXISTS
    assert server.worlds.get("good").hello.world_name != "intruder"
    assert_serving(server, good, 1)
    good.close()  # once the first session is gone, the id is free again
    assert wait_until(lambda: "good" not in server.worlds)
    assert isinstance(replies(raw_session, keys.hello("good"), encode(intruder))[0], ServerInfo)


def test_worlds_on_one_shared_session_come_and_go_alone(endpoint):
    """The worlds of a process share one session: a world that ends undeclares only its own token and
    subscribers, so the server forgets it while its neighbour, on the same still-open session, keeps stepping."""
    server = start(endpoint)
    try:
        with SharedSession([endpoint]) as shared:
            first, second = (WorldClient(WorldHello(world_id=n), shared_session=shared) for n in ("first", "second"))
            for world in (first, second):
                world.connect()
                world.send_map(probe_map(world.world_id))
                assert world.step(probe_observation(world.world_id, 0)).step == 0
            session = shared.get()
            first.close()
            assert wait_until(lambda: "first" not in server.worlds)
            assert "second" in server.worlds and shared.get() is session
            assert second.step(probe_observation("second", 1)).step == 1
            second.close()
            assert wait_until(lambda: len(server.worlds) == 0)
    finally:
        server.stop()


@pytest.mark.slow
def test_a_world_without_a_liveliness_token_is_forgotten_after_the_idle_timeout(endpoint):
    server = start(endpoint, idle_timeout_s=1.5)
    session = open_session("client", connect=[endpoint])
    try:
        for i in range(5):
            replies(session, keys.hello(f"tokenless-{i}"), encode(WorldHello(world_id=f"tokenless-{i}")))
        assert len(server.worlds) == 5
        assert wait_until(lambda: len(server.worlds) == 0, timeout_s=10.0)
    finally:
        session.close()
        server.stop()


@pytest.mark.slow
def test_a_world_with_a_token_is_kept_past_the_idle_timeout(endpoint):
    server = start(endpoint, idle_timeout_s=0.5)
    try:
        with WorldClient(WorldHello(world_id="patient"), connect=[endpoint]) as world:
            time.sleep(2.0)
            assert "patient" in server.worlds
            world.send_map(probe_map("patient"))
            assert world.step(probe_observation("patient", 0)).step == 0
    finally:
        server.stop()


def body(**overrides) -> dict:
    base = json.loads(encode(probe_observation("good", 7))[8:].decode())
    base["body"].update(overrides)
    return base


def test_versions_both_ways(server, good, raw_session):
    older = replies(raw_session, keys.step("good"), raw(body(protocol_version="1.0.0")))[0]
    assert isinstance(older, Action) and older.step == 7
    newer = replies(raw_session, keys.step("good"), raw(body(protocol_version="1.9.0", future_field={"x": 1})))[0]
    assert isinstance(newer, Action), "a newer minor's optional field is ignored"
    same = replies(raw_session, keys.step("good"), raw(body(future_field=1)))[0]
    assert isinstance(same, ErrorMessage) and same.code == ErrorCode.INVALID and same.field == "future_field"
    for bad in ("01.0.0", "1.0", "١.٠.٠", "2.0.0"):
        refused = replies(raw_session, keys.step("good"), raw(body(protocol_version=bad)))[0]
        assert isinstance(refused, ErrorMessage) and refused.code == ErrorCode.VERSION_MISMATCH, bad


@pytest.mark.parametrize(
    ("change", "code", "field"),
    [
        ({"step": True}, ErrorCode.INVALID, "step"),
        ({"sim_time_s": "1.0"}, ErrorCode.INVALID, "sim_time_s"),
        ({"step": 10**400}, ErrorCode.INVALID, None),
        (
            {"ego": {"x_m": 1e300, "y_m": 0.0, "yaw_rad": 0.0, "vx_mps": 0.0, "vy_mps": 0.0}},
            ErrorCode.INVALID,
            "ego.x_m",
        ),
        (
            {"ego": {"x_m": {"$array": 0}, "y_m": 0.0, "yaw_rad": 0.0, "vx_mps": 0.0, "vy_mps": 0.0}},
            ErrorCode.MALFORMED,
            "arrays",
        ),
        ({"world_id": "good#2"}, ErrorCode.INVALID, "world_id"),
    ],
)
@pytest.mark.slow
def test_values_that_were_coerced_or_unbounded_are_refused_naming_the_field(
    server, good, raw_session, change, code, field
):
    refused = replies(raw_session, keys.step("good"), raw(body(**change)))[0]
    assert isinstance(refused, ErrorMessage) and refused.code == code, refused
    if field is not None:
        assert refused.field == field
    assert_serving(server, good, 1)


def test_an_invalid_world_id_in_the_key_is_invalid_not_internal(server, raw_session):
    refused = replies(raw_session, "bcssn/v1/world/a b/step", encode(probe_observation("good", 0)))[0]
    assert refused.code == ErrorCode.INVALID and refused.field == "world_id"


def test_a_loop_that_fails_anyway_stops_the_server_instead_of_living_on_deaf(endpoint):
    class Broken(Server):  # fault injection: a bug outside every per-event guard
        def _sweep(self) -> None:
            raise RuntimeError("bug")

    server = Broken(ServerSettings(listen=[endpoint]), make_planner("constant-velocity")).start()
    try:
        server.wait()  # returns: the loop stopped the server
        assert isinstance(server.failure, RuntimeError)
    finally:
        server.stop()


def test_a_refusal_tells_the_world_which_request_it_answers(server, good, raw_session):
    with pytest.raises(ProtocolError) as caught:
        good.step(probe_observation("good", 3, episode_id=5))
    assert caught.value.code == ErrorCode.NO_MAP
    assert wait_until(
        lambda: any(
            e.step == 3 and e.episode_id == 5 and e.key == keys.step("good", good.server_id) for e in list(good.errors)
        )
    )


def test_two_servers_on_one_mesh_each_world_served_by_one_and_moved_when_its_server_goes(endpoint):
    import threading

    first = start(endpoint, server_id="first")
    second = Server(
        ServerSettings(connect=[endpoint], planner="constant-velocity", server_id="second"),
        make_planner("constant-velocity"),
    ).start()
    steps_per_world, worlds = 60, [f"mesh-{i}" for i in range(6)]
    served_by: dict[str, set[str]] = {w: set() for w in worlds}
    errors: list[BaseException] = []
    halfway = threading.Barrier(len(worlds) + 1, timeout=60)

    def drive(world_id: str) -> None:
        try:
            with WorldClient(
                WorldHello(world_id=world_id), connect=[endpoint], query_timeout_s=3.0, reconnect_deadline_s=30.0
            ) as world:
                world.send_map(probe_map(world_id))
                for step in range(steps_per_world):
                    if step == steps_per_world // 2:
                        halfway.wait()
                    assert world.step(probe_observation(world_id, step)).step == step
                    served_by[world_id].add(world.server_id)
        except BaseException as exc:  # reported to the test thread below
            errors.append(exc)

    try:
        assert wait_until(lambda: len(replies_on_all_servers(endpoint)) == 2)
        threads = [threading.Thread(target=drive, args=(w,)) for w in worlds]
        for thread in threads:
            thread.start()
        halfway.wait()
        on_second = {w for w, servers in served_by.items() if "second" in servers}
        second.stop()  # its liveliness token goes: its worlds find the first server
        for thread in threads:
            thread.join(120)
        assert not errors, errors
    finally:
        second.stop()
        first.stop()
    first_steps, second_steps = first.stats().steps_by_world, second.stats().steps_by_world
    assert on_second and set(first_steps) - on_second, "worlds that arrive together spread over both servers"
    for world_id in worlds:  # every step planned exactly once, by one server or the other
        assert first_steps.get(world_id, 0) + second_steps.get(world_id, 0) == steps_per_world, world_id
    assert all("first" in served_by[w] for w in on_second)


@pytest.mark.parametrize("consolidation", ["default", "none"])
def test_discovery_as_the_docs_tell_a_client_finds_every_server(endpoint, consolidation):
    """A client written from the contract queries bcssn/v1/server/*/info with target ALL; Zenoh's default
    consolidation keeps one reply per key, so each server must answer on its own key, not the query's."""
    first = start(endpoint, server_id="first")
    second = Server(
        ServerSettings(connect=[endpoint], planner="constant-velocity", server_id="second"),
        make_planner("constant-velocity"),
    ).start()
    options = {} if consolidation == "default" else {"consolidation": zenoh.ConsolidationMode.NONE}
    session = open_session("client", connect=[endpoint])

    def found() -> list[str]:
        answers = session.get(keys.ALL_SERVERS_INFO, target=zenoh.QueryTarget.ALL, timeout=2.0, **options)
        return sorted(decode(r.ok.payload.to_bytes()).server_id for r in answers if r.ok is not None)

    try:
        assert wait_until(lambda: found() == ["first", "second"], timeout_s=20.0)
        replies = [r for r in session.get(keys.ALL_SERVERS_INFO, target=zenoh.QueryTarget.ALL, timeout=2.0)]
        assert sorted(str(r.ok.key_expr) for r in replies if r.ok is not None) == [
            keys.server_info("first"),
            keys.server_info("second"),
        ]
    finally:
        session.close()
        second.stop()
        first.stop()


def replies_on_all_servers(endpoint: str) -> list[ServerInfo]:
    session = open_session("client", connect=[endpoint])
    try:
        return [decode(r.ok.payload.to_bytes()) for r in discover_servers(session, 1.0) if r.ok is not None]
    finally:
        session.close()


def test_a_seeded_fuzz_campaign_is_answered_case_by_case_while_a_world_steps(server, good, raw_session):
    from unity_protocol.fuzz import CATEGORIES, cases

    assert isinstance(replies(raw_session, keys.hello("fuzz"), encode(WorldHello(world_id="fuzz")))[0], ServerInfo)
    replies(raw_session, keys.map_("fuzz"), encode(probe_map("fuzz")))
    server.settings = server.settings.model_copy(update={"batch_window_ms": 0.0})  # hundreds of queries: no company
    answered: dict[str, dict[str, int]] = {name: {} for name in CATEGORIES}
    for i, case in enumerate(cases(40, "fuzz", seed=1)):
        answer = [
            case.decode_reply(r.ok.payload.to_bytes())
            for r in raw_session.get(case.key(server.server_id), payload=case.payload, timeout=15.0)
            if r.ok is not None
        ]
        assert len(answer) == 1, (case.category, case.payload[:80])
        assert not isinstance(answer[0], Action), (case.category, case.payload[:80])
        code = answer[0].code.value if isinstance(answer[0], ErrorMessage) else type(answer[0]).__name__
        answered[case.category][code] = answered[case.category].get(code, 0) + 1
        if i % 50 == 0:
            assert_serving(server, good, i)
    assert "internal" not in {code for codes in answered.values() for code in codes}, answered
    assert_serving(server, good, 10_000)
