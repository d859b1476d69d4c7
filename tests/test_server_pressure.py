"""Back-pressure (issue 32): one client with valid access floods the server on its own keys, and every other world
is still served; what is over quota is refused rate_limited, unread; wildcard keys get a typed refusal; the
server's listeners stay on loopback; a stop does not wait for the backlog. Real Zenoh on loopback, no timings
asserted except that a stop ends long before its backlog would."""

import dataclasses
import json
import logging
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
import zenoh

from bcssn_sim.run.processes import constant_velocity_serve_command, start_server
from bridge.client import WorldClient
from bridge.endpoints import DEFAULT_ENDPOINT, free_endpoint
from bridge.session import open_session, zenoh_config
from model.planners.registry import make_planner
from server.server import Server
from server.settings import ServerSettings
from tests.test_server import wait_until
from tests.test_server_reliability import replies
from unity_protocol import codec, keys
from unity_protocol.codec import encode
from unity_protocol.errors import ErrorCode
from unity_protocol.messages import Action, ErrorMessage, ServerInfo, WorldHello
from world.probe import probe_map, probe_observation


def start(endpoint: str, **settings) -> Server:
    return Server(
        ServerSettings(listen=[endpoint], planner="constant-velocity", recording=False, **settings),
        make_planner("constant-velocity"),
    ).start()


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@contextmanager
def serving(endpoint: str, **settings) -> Iterator[tuple[Server, zenoh.Session]]:
    """A server, and a raw client session of the misbehaving world, both closed at the end."""
    server = start(endpoint, **settings)
    try:
        with open_session("client", connect=[endpoint]) as session:
            yield server, session
    finally:
        server.stop()


def victim(endpoint: str) -> WorldClient:
    world = WorldClient(WorldHello(world_id="victim"), connect=[endpoint], reconnect_deadline_s=20.0)
    world.connect()
    world.send_map(probe_map("victim"))
    return world


def hello(session, world_id: str) -> object:
    return replies(session, keys.hello(world_id), encode(WorldHello(world_id=world_id)))[0]


def test_a_flood_of_observations_is_refused_rate_limited_and_the_victim_loses_no_step(endpoint):
    with serving(endpoint, world_messages_per_s=200.0) as (server, session):
        good = victim(endpoint)
        assert isinstance(hello(session, "flood"), ServerInfo)
        replies(session, keys.map_("flood"), encode(probe_map("flood")))
        errors: list[ErrorMessage] = []
        subscriber = session.declare_subscriber(
            keys.error("flood"), lambda sample: errors.append(codec.decode(sample.payload.to_bytes()))
        )
        payload = encode(probe_observation("flood", 0))
        done = threading.Event()

        def flood() -> None:
            while not done.is_set():
                for _ in range(500):
                    session.put(keys.observation("flood"), payload)
                time.sleep(0.001)

        thread = threading.Thread(target=flood, daemon=True)
        thread.start()
        try:
            assert [good.step(probe_observation("victim", i)).step for i in range(30)] == list(range(30))
        finally:
            done.set()
            thread.join()
        assert good.unanswered == 0
        assert server.inbox_stats().get("source_rate", 0) > 0
        assert wait_until(lambda: any(e.code == ErrorCode.RATE_LIMITED for e in errors))
        subscriber.undeclare()
        good.close()


def test_queries_past_a_worlds_pending_quota_are_answered_rate_limited_none_unanswered(endpoint):
    with serving(endpoint, world_pending=2, batch_window_ms=100.0) as (server, session):
        assert isinstance(hello(session, "burst"), ServerInfo)
        replies(session, keys.map_("burst"), encode(probe_map("burst")))
        payload = encode(probe_observation("burst", 0))
        handlers = [session.get(keys.step("burst"), payload=payload, timeout=10) for _ in range(40)]
        answers = [[codec.decode(r.ok.payload.to_bytes()) for r in h if r.ok is not None] for h in handlers]
        assert all(len(a) == 1 for a in answers), answers
        kinds = [type(a[0]) for a in answers]
        assert Action in kinds
        limited = [a[0] for a in answers if isinstance(a[0], ErrorMessage)]
        assert limited and all(e.code == ErrorCode.RATE_LIMITED for e in limited)


def test_a_message_over_the_limit_is_dropped_by_zenoh_before_the_server_copies_it(endpoint):
    with serving(endpoint, max_message_bytes=64_000) as (server, session):
        good = victim(endpoint)
        session.put(keys.observation("big"), b"x" * 4_000_000)  # Zenoh's max_message_size: never reassembled
        refused = replies(session, keys.step("big"), b"y" * 100_000)  # inside Zenoh's margin: refused unread
        assert [r.code for r in refused if isinstance(r, ErrorMessage)] == [ErrorCode.OVERSIZED]
        assert good.step(probe_observation("victim", 0)).step == 0
        assert server.inbox_stats().get("oversized") == 1
        good.close()


def test_the_number_of_worlds_is_capped(endpoint):
    with serving(endpoint, max_worlds=3) as (server, session):
        assert all(isinstance(hello(session, f"w{i}"), ServerInfo) for i in range(3))
        refused = hello(session, "w3")
        assert isinstance(refused, ErrorMessage) and refused.code == ErrorCode.RATE_LIMITED
        assert isinstance(hello(session, "w0"), ServerInfo)  # a registered world may still re-announce
        assert len(server.worlds) == 3


@pytest.mark.parametrize("key", ["bcssn/v1/**", "bcssn/v1/world/*/step", "bcssn/v1/world/**", "**"])
def test_wildcard_queries_get_a_typed_refusal_and_no_traceback(endpoint, key, caplog):
    with serving(endpoint) as (server, session):
        with caplog.at_level(logging.WARNING, logger="server"):
            answers = replies(session, key, encode(probe_observation("x", 0)))
        assert answers and all(isinstance(a, (ErrorMessage, ServerInfo)) for a in answers), answers
        assert {a.code for a in answers if isinstance(a, ErrorMessage)} <= {ErrorCode.INVALID, ErrorCode.MALFORMED}
        assert [r for r in caplog.records if r.exc_info] == []
        assert ErrorCode.INTERNAL.value not in server.refusals


def test_a_refused_message_is_parsed_once(endpoint, monkeypatch):
    with serving(endpoint) as (server, session):
        assert isinstance(hello(session, "twice"), ServerInfo)
        calls = []
        split = codec._split
        monkeypatch.setattr(
            codec, "_split", lambda view: (calls.append(threading.current_thread().name), split(view))[1]
        )
        body = probe_observation("twice", 3).model_dump(mode="json", exclude={"kind"})
        body["ego"] = "not an ego"
        refused = replies(session, keys.step("twice"), codec.MAGIC + _framed(body))[0]
        assert isinstance(refused, ErrorMessage) and refused.code == ErrorCode.INVALID
        assert (refused.episode_id, refused.step) == (0, 3)
        assert calls.count("bcssn-server-loop") == 1  # the server's own parse (the test decodes the reply too)


def _framed(body: dict) -> bytes:
    header = json.dumps({"type": "observation", "body": body, "arrays": []}).encode()
    return len(header).to_bytes(4, "little") + header


def test_hellos_for_many_world_ids_are_logged_as_a_summary(endpoint, caplog):
    with serving(endpoint) as (server, session):
        with caplog.at_level(logging.INFO, logger="server.server"):
            for i in range(60):
                hello(session, f"many-{i}")
        said = [r for r in caplog.records if "said hello" in r.getMessage()]
        assert len(said) < 10, len(said)
        assert len(server.worlds) == 60


@pytest.mark.slow
def test_a_stop_does_not_wait_for_the_backlog(endpoint, caplog):
    """A stop drops what is queued instead of handling it. The loop is held inside one event while maps pile up
    (on its own it keeps up with four senders, so no backlog would form), then a stop is asked and the loop let
    go: the stopping server drops the backlog, which a server that drained it first would not."""
    server = start(endpoint, world_pending=64, inbox_messages=100_000, world_bytes_per_s=1 << 30)
    server._events.limits = dataclasses.replace(server._events.limits, world_maps_per_s=1e9)
    held, release = threading.Event(), threading.Event()
    handle = server._handle

    def held_handle(events):
        held.set()
        release.wait(60.0)
        handle(events)

    server._handle = held_handle
    big_map = encode(probe_map("backlog").model_copy(update={"lanes": probe_map("backlog").lanes * 200}))
    senders = [open_session("client", connect=[endpoint]) for _ in range(4)]
    try:
        deadline = time.monotonic() + 60.0  # puts before a session knows the subscriber go nowhere: keep sending
        while len(server._events) < 200 and time.monotonic() < deadline:
            for i, sender in enumerate(senders):
                for world in range(25):
                    sender.put(keys.map_(f"b{i}-{world}"), big_map)
        queued = len(server._events)
        assert held.is_set() and queued >= 200, server.inbox_stats()
        stopper = threading.Thread(target=server.stop)
        with caplog.at_level(logging.WARNING, logger="server.server"):
            began = time.monotonic()
            stopper.start()
            assert wait_until(server._stop.is_set, timeout_s=10)
            release.set()  # the loop ends its one event and sees the stop
            stopper.join(30.0)
            assert not stopper.is_alive() and time.monotonic() - began < 10.0
        dropped = [r.args[0] for r in caplog.records if "dropped" in r.getMessage() and r.args]
        assert dropped and dropped[0] >= queued // 2, (queued, dropped)
    finally:
        release.set()
        for sender in senders:
            sender.close()
        server.stop()


def test_listeners_stay_on_loopback_unless_named(tmp_path):
    assert ServerSettings(connect=["tcp/127.0.0.1:7447"]).listen_endpoints == []
    no_listen = tmp_path / "zenoh.json5"
    no_listen.write_text(json.dumps({"mode": "router"}))
    assert json.loads(zenoh_config("router", config_file=no_listen).get_json("listen/endpoints")) == [DEFAULT_ENDPOINT]
    assert json.loads(zenoh_config("peer", config_file=no_listen).get_json("listen/endpoints")) == []
    named = tmp_path / "named.json5"
    named.write_text(json.dumps({"listen": {"endpoints": ["tcp/127.0.0.1:7999"]}}))
    assert json.loads(zenoh_config("router", config_file=named).get_json("listen/endpoints")) == ["tcp/127.0.0.1:7999"]


def test_maps_past_a_worlds_map_quota_are_answered_rate_limited(endpoint):
    """A map costs the loop a decode and a conversion: a world that sends maps faster than its quota (a burst of
    twice world_maps_per_s) gets rate_limited for the rest, every query answered."""
    with serving(endpoint, world_pending=64) as (server, session):
        assert isinstance(hello(session, "mapper"), ServerInfo)
        payload = encode(probe_map("mapper"))
        handlers = [session.get(keys.map_("mapper"), payload=payload, timeout=10) for _ in range(60)]
        answers = [[codec.decode(r.ok.payload.to_bytes()) for r in h if r.ok is not None] for h in handlers]
        assert all(len(a) == 1 for a in answers), answers
        limited = [a[0] for a in answers if isinstance(a[0], ErrorMessage)]
        assert limited and all(e.code == ErrorCode.RATE_LIMITED for e in limited)
        assert sum(isinstance(a[0], ServerInfo) for a in answers) >= 16
        assert server.inbox_stats().get("source_maps", 0) == len(limited)


def quiet_server() -> Server:
    """A server that is never started: its loop's methods called by hand."""
    return Server(ServerSettings(planner="constant-velocity", recording=False), make_planner("constant-velocity"))


def test_a_bursts_tail_under_the_trim_threshold_is_trimmed_once_the_burst_ends(monkeypatch):
    import server.server as server_module

    trims: list[int] = []
    monkeypatch.setattr(server_module, "_malloc_trim", lambda: trims.append(1))
    server = quiet_server()
    server._bytes_since_trim = 3 * server_module.TRIM_QUIET_BYTES  # a burst's tail, far under TRIM_AFTER_BYTES
    server._trim_after_burst(worlds_freed=False)  # the second it arrived in: still a burst
    assert trims == []
    server._trim_after_burst(worlds_freed=False)  # a quiet second: the burst ended
    assert trims == [1]
    server._trim_after_burst(worlds_freed=False)
    assert trims == [1]
    server._trim_after_burst(worlds_freed=True)  # a hello flood's worlds, freed seconds after its payloads
    assert trims == [1, 1]


def test_a_rounds_steps_are_planned_before_its_maps_are_decoded(monkeypatch):
    from server.server import _Event

    server = quiet_server()
    order: list[str] = []
    monkeypatch.setattr(server, "_dispatch", lambda event: order.append(event.kind))
    monkeypatch.setattr(server, "_plan", lambda pending: order.append("plan"))
    server._handle([_Event("map", keys.map_("a")), _Event("step", keys.step("b")), _Event("episode", keys.step("c"))])
    assert order == ["step", "episode", "plan", "map", "plan"]


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_serve_process_flooded_with_maps_exits_soon_after_a_signal(endpoint, signum):
    """bcssn-sim serve under a flood: the signal stops it within about two seconds (bench/flood.py: 0.4-0.8 s on a
    loaded 2-core machine); the bound here is generous."""
    server, _ = start_server(constant_velocity_serve_command(endpoint))
    done = threading.Event()
    try:
        with open_session("client", connect=[endpoint]) as session:
            assert isinstance(hello(session, "flood"), ServerInfo)
            payload = encode(probe_map("flood").model_copy(update={"lanes": probe_map("flood").lanes * 500}))

            def flood() -> None:
                while not done.is_set():
                    session.put(keys.map_("flood"), payload)

            thread = threading.Thread(target=flood, daemon=True)
            thread.start()
            time.sleep(2.0)
            began = time.monotonic()
            server.send_signal(signum)
            assert server.wait(timeout=20) == 0
            assert time.monotonic() - began < 10.0
            done.set()
            thread.join(timeout=10)
    finally:
        done.set()
        if server.poll() is None:
            server.kill()
            server.wait()


def test_the_server_caps_mallocs_arenas_unless_the_environment_names_a_number(monkeypatch):
    """Thread arenas keep their tops after malloc_trim (a flood's RSS stayed): the server shares two between its
    threads, unless MALLOC_ARENA_MAX says otherwise."""
    import server.server as server_module

    calls: list[tuple[int, int]] = []

    class Libc:
        def mallopt(self, parameter: int, value: int) -> int:
            calls.append((parameter, value))
            return 1

    monkeypatch.setattr(server_module, "_LIBC", Libc())
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    server_module._limit_malloc_arenas()
    assert calls == [(-8, server_module.MALLOC_ARENAS)]
    monkeypatch.setenv("MALLOC_ARENA_MAX", "8")
    server_module._limit_malloc_arenas()
    assert len(calls) == 1
