"""The server's outgoing messages (query replies and puts), sent in order by a thread of their own.

``Query.reply`` and ``Query.drop`` release the GIL while Zenoh works (zenoh-python 1.10, src/query.rs: ``reply``
ends in ``utils::wait``, which runs the send inside ``py.allow_threads``, and ``drop`` drops the Rust query inside
``allow_threads``), so a sender thread lets the planning loop decode and plan the next batch while the replies of
the last one go out. One thread and one FIFO keep the order the loop chose: a query's reply comes before its
drop, and an ErrorMessage's reply before the same refusal on the world's error key.
"""

import logging
import queue
import threading
import time
from typing import Any

import zenoh

log = logging.getLogger(__name__)

CAPACITY = 4096  # messages: a full outbox makes the loop wait (backpressure) instead of growing without bound
_CLOSE = None


class Outbox:
    """``reply`` and ``put`` return at once; ``close`` sends what is queued, then ends the thread.

    Whatever is sent after ``close`` (a loop that outlived ``Server.stop``'s join) goes out in the caller's thread,
    as it did before this class existed, so nothing is dropped unanswered. A send that fails (the querier is gone,
    the session is closing) is one debug line: the querier has nobody to tell, and the next message goes on.
    """

    def __init__(self, session: zenoh.Session, capacity: int = CAPACITY) -> None:
        self._session = session
        self._queue: queue.Queue[tuple[Any, str, bytes] | None] = queue.Queue(maxsize=capacity)
        self._closed = threading.Lock()  # held once closed: a send either queues before the close, or runs inline
        self._is_closed = False
        self._deadline_s: float | None = None  # set by close: what is still queued after it is dropped
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name="bcssn-server-outbox", daemon=True)
        self._thread.start()

    def reply(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        """Reply to ``query`` on ``key`` and finalize it (the querier's get() ends when the query is dropped)."""
        self._send((query, key, payload))

    def put(self, key: str, payload: bytes) -> None:
        self._send((None, key, payload))

    def close(self, timeout_s: float = 1.0) -> None:
        """Send what is queued for at most ``timeout_s``, drop the rest (a stop must not wait for a backlog; a
        dropped query ends for its querier with no reply), then stop the thread."""
        with self._closed:
            if self._is_closed:
                return
            self._is_closed = True
            self._deadline_s = time.monotonic() + timeout_s
            self._queue.put(_CLOSE)
        self._thread.join(timeout=timeout_s + 1.0)
        if self._thread.is_alive():
            log.warning("the outbox did not stop in %.1f s; its last messages may be lost", timeout_s)
        if self.dropped:
            log.warning("the stopping server dropped %d unsent replies and puts", self.dropped)

    def _send(self, message: tuple[Any, str, bytes]) -> None:
        with self._closed:
            if not self._is_closed:
                self._queue.put(message)
                return
        _deliver(self._session, message)

    def _run(self) -> None:
        while (message := self._queue.get()) is not _CLOSE:
            if self._deadline_s is not None and time.monotonic() > self._deadline_s:
                self.dropped += 1
                continue
            try:
                _deliver(self._session, message)
            except Exception:  # a bug here must not stop the replies of every other world
                log.exception("could not send on %s", message[1][:160])


def _deliver(session: zenoh.Session, message: tuple[Any, str, bytes]) -> None:
    query, key, payload = message
    if query is None:
        try:
            session.put(key, payload)
        except zenoh.ZError as exc:  # the session is closing: nobody is left to tell
            log.debug("could not put on %s: %s", key, exc)
        return
    try:
        query.reply(key, payload)
    except zenoh.ZError as exc:  # the querier is gone, or the session is closing
        log.debug("could not reply on %s: %s", key, exc)
    finally:
        query.drop()
