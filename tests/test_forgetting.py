"""What the server forgets, with the clock passed in (no waiting): a hello alone is held only briefly, and the log
throttle keeps nothing of a flood's invented world ids once their interval is over."""

import pytest

from model.scene import RoadMap
from server.inbox import Inbox, InboxLimits
from server.server import _Throttle
from server.worlds import WorldRegistry
from unity_protocol.errors import ErrorCode, ProtocolError
from unity_protocol.messages import WorldHello


def registry(idle_timeout_s: float = 60.0, hello_grace_s: float = 5.0) -> WorldRegistry:
    return WorldRegistry(idle_timeout_s=idle_timeout_s, hello_grace_s=hello_grace_s)


def hello(world_id: str, instance_id: str = "one") -> WorldHello:
    return WorldHello(world_id=world_id, instance_id=instance_id)


def test_a_world_that_said_only_hello_is_forgotten_after_the_grace_not_the_idle_timeout():
    worlds = registry()
    state = worlds.register(hello("lurker"))
    assert worlds.forget_idle(state.registered_s + 4.9) == []
    assert worlds.forget_idle(state.registered_s + 5.1) == ["lurker"]
    assert "lurker" not in worlds


def test_messages_without_a_map_do_not_extend_the_grace():
    worlds = registry()
    state = worlds.register(hello("stepper"))
    state.last_seen_s = state.registered_s + 4.0  # a refused step (no map) touched it
    assert worlds.forget_idle(state.registered_s + 5.1) == ["stepper"]


def test_a_world_that_sent_a_map_is_kept_until_the_idle_timeout():
    worlds = registry()
    state = worlds.register(hello("driver"))
    state.start_episode(0, RoadMap())
    assert worlds.forget_idle(state.registered_s + 30.0) == []
    assert worlds.forget_idle(state.last_seen_s + 60.1) == ["driver"]


def test_a_world_with_a_liveliness_token_is_never_forgotten_for_silence():
    worlds = registry()
    state = worlds.register(hello("tokened"))
    worlds.set_alive("tokened", True)
    assert worlds.forget_idle(state.registered_s + 1000.0) == []


def test_a_forgotten_hello_only_world_frees_its_id_for_another_instance():
    worlds = registry()
    state = worlds.register(hello("taken", "first"))
    with pytest.raises(ProtocolError) as refused:
        worlds.register(hello("taken", "second"))
    assert refused.value.code == ErrorCode.WORLD_EXISTS
    worlds.forget_idle(state.registered_s + 5.1)
    assert worlds.register(hello("taken", "second")).hello.instance_id == "second"


def test_the_grace_never_outlasts_the_idle_timeout():
    worlds = registry(idle_timeout_s=2.0, hello_grace_s=5.0)
    state = worlds.register(hello("brief"))
    assert worlds.forget_idle(state.registered_s + 2.1) == ["brief"]


def test_the_log_throttle_forgets_a_floods_keys_and_tells_what_it_held_back():
    throttle = _Throttle(interval_s=1.0, per_interval=20)
    printed = [throttle(("refused", f"invented-{i}", "rate_limited"), now_s=100.0) for i in range(500)]
    assert sum(p is not None for p in printed) == 20
    assert throttle(("refused", "invented-0", "rate_limited"), now_s=100.5) is None  # within its interval
    throttle.forget_quiet(now_s=100.9)
    assert len(throttle._last) == 20  # the printed keys, until their interval is over; the others were never kept
    throttle.forget_quiet(now_s=101.0)
    assert throttle._last == {}
    assert throttle(("idle",), now_s=101.0) == " (+481 more lines held back)"


def test_the_inbox_refuses_a_new_source_past_its_cap_unread_and_keeps_serving_the_known_ones():
    limits = InboxLimits(
        world_pending=4,
        world_messages_per_s=100.0,
        world_bytes_per_s=1e6,
        inbox_messages=100,
        inbox_bytes=1_000_000,
        max_message_bytes=1000,
        inbox_sources=3,
    )
    inbox: Inbox[str] = Inbox(limits)
    made: list[str] = []

    def offer(source: str) -> str:
        def make() -> str:
            made.append(source)
            return source

        return inbox.offer(source, 10, make)

    assert [offer(f"w{i}") for i in range(3)] == ["", "", ""]
    assert offer("invented") == "inbox_sources" and made == ["w0", "w1", "w2"]  # refused before its copy
    assert offer("w0") == ""  # a known source is still admitted
    assert sorted(inbox.take_round()) == ["w0", "w1", "w2"]
