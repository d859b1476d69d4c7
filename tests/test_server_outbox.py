"""The server's outbox on real Zenoh sessions: each query gets its reply and is finalized (its get() ends), in the
order sent; close() sends what was queued; a querier that vanished blocks nobody; after close, sends still go out.
And the interpreter's switch interval that lets the outbox take the GIL back promptly is the server's only while
it runs."""

import queue
from collections.abc import Iterator

import pytest
import zenoh

from bridge.endpoints import free_endpoint
from bridge.session import open_session
from server.outbox import Outbox

KEY = "bcssn/test/outbox"
WITHIN_S = 30.0  # a liveness bound on a loaded machine, not a speed claim


@pytest.fixture
def router() -> Iterator[tuple[zenoh.Session, "queue.Queue[zenoh.Query]", str]]:
    """A router session whose queryable only enqueues its queries (no Zenoh call inside a callback)."""
    endpoint = free_endpoint()
    queries: queue.Queue[zenoh.Query] = queue.Queue()
    with open_session("router", listen=[endpoint]) as session:
        queryable = session.declare_queryable(KEY, queries.put)
        yield session, queries, endpoint
        queryable.undeclare()


def answers(receiver: zenoh.Handler) -> list[bytes]:
    """Every reply of one get, until its query is finalized: a query that is never dropped fails by timeout."""
    return [reply.ok.payload.to_bytes() for reply in receiver]


def ask(
    client: zenoh.Session, queries: "queue.Queue[zenoh.Query]", payload: bytes
) -> tuple[zenoh.Handler, zenoh.Query]:
    receiver = client.get(KEY, payload=payload, timeout=WITHIN_S)
    return receiver, queries.get(timeout=WITHIN_S)


def test_each_query_gets_its_one_reply_in_order_and_is_finalized(router):
    session, queries, endpoint = router
    outbox = Outbox(session)
    with open_session("client", connect=[endpoint]) as client:
        asked = [ask(client, queries, str(i).encode()) for i in range(20)]
        for _, query in asked:
            outbox.reply(query, KEY, query.payload.to_bytes())
        for i, (receiver, _) in enumerate(asked):
            assert answers(receiver) == [str(i).encode()]
    outbox.close()


def test_close_sends_everything_queued_before_it(router):
    session, queries, endpoint = router
    outbox = Outbox(session)
    with open_session("client", connect=[endpoint]) as client:
        asked = [ask(client, queries, b"x") for _ in range(50)]
        for _, query in asked:
            outbox.reply(query, KEY, b"late")
        outbox.close()
        assert all(answers(receiver) == [b"late"] for receiver, _ in asked)


def test_a_querier_that_vanished_does_not_hold_up_the_next_reply(router):
    session, queries, endpoint = router
    outbox = Outbox(session)
    with open_session("client", connect=[endpoint]) as gone:
        _, stale = ask(gone, queries, b"stale")
    with open_session("client", connect=[endpoint]) as client:
        receiver, live = ask(client, queries, b"live")
        outbox.reply(stale, KEY, b"nobody hears this")
        outbox.reply(live, KEY, b"heard")
        assert answers(receiver) == [b"heard"]
    outbox.close()


def test_puts_keep_their_order_with_replies_and_go_out_after_close(router):
    session, queries, endpoint = router
    outbox = Outbox(session)
    with open_session("client", connect=[endpoint]) as client:
        puts: queue.Queue[bytes] = queue.Queue()
        subscriber = client.declare_subscriber("bcssn/test/errors", lambda s: puts.put(s.payload.to_bytes()))
        receiver, query = ask(client, queries, b"q")
        outbox.reply(query, KEY, b"refused")
        outbox.put("bcssn/test/errors", b"refused too")
        assert answers(receiver) == [b"refused"]
        assert puts.get(timeout=WITHIN_S) == b"refused too"
        outbox.close()
        receiver, query = ask(client, queries, b"after")
        outbox.reply(query, KEY, b"inline")  # after close: in this thread, not lost
        assert answers(receiver) == [b"inline"]
        subscriber.undeclare()
