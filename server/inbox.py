"""The server's inbox: what Zenoh callbacks hand the planning loop, bounded per sender and in total.

A callback calls ``offer`` and nothing else: it takes one short lock, never a Zenoh call. Each source (a world
id, or the shared ``server/info`` keys) has its own FIFO, and the loop takes one event per source per round,
so a world that floods waits behind itself, not in front of everyone else. A source is admitted while it is
within its quotas (pending messages, messages per second, bytes per second, token buckets refilled over one
second) and the inbox within its global caps; what is over quota is refused before its payload is copied out of
Zenoh (``Admission``), so a flood costs the server a counter, not memory. Streaming observations of one world
replace each other while they wait (the latest wins), as they always did inside a batch.
"""

import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

Item = TypeVar("Item")


@dataclass(frozen=True)
class InboxLimits:
    """The quotas and caps, named as the server's settings that set them."""

    world_pending: int
    world_messages_per_s: float
    world_bytes_per_s: float
    inbox_messages: int
    inbox_bytes: int
    max_message_bytes: int
    inbox_sources: int
    """Sources tracked at once (the server passes twice its max_worlds, plus the shared keys): a message from a new
    source past it is refused unread. Source names are the senders' choice (world ids in keys), and each costs a
    queue and three buckets until it has been idle IDLE_SOURCE_S: invented ids must not grow that table."""
    world_maps_per_s: float = 8.0
    """Maps a world may send per second (a burst of twice that): a map costs the loop a decode and a conversion
    (~13 ms for 0.2 MB of lanes), a step a fraction of it, and a world sends one map per episode."""


class Admission(str):
    """Why ``offer`` refused (empty string: admitted; falsy)."""


ADMITTED = Admission("")


class _Bucket:
    """A token bucket holding at most one second's worth (and at least one largest message, for bytes)."""

    __slots__ = ("capacity", "rate", "tokens", "stamp")

    def __init__(self, rate: float, capacity: float, now: float) -> None:
        self.rate, self.capacity, self.tokens, self.stamp = rate, capacity, capacity, now

    def take(self, amount: float, now: float) -> bool:
        self.tokens = min(self.capacity, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens < amount:
            return False
        self.tokens -= amount
        return True


class _Source(Generic[Item]):
    __slots__ = ("queue", "messages", "bytes", "maps", "last_s", "tail_replaceable")

    def __init__(self, limits: InboxLimits, now: float) -> None:
        self.queue: deque[tuple[Item, int]] = deque()
        self.messages = _Bucket(limits.world_messages_per_s, max(1.0, limits.world_messages_per_s), now)
        byte_capacity = max(limits.world_bytes_per_s, float(limits.max_message_bytes))
        self.bytes = _Bucket(limits.world_bytes_per_s, byte_capacity, now)
        self.maps = _Bucket(limits.world_maps_per_s, max(1.0, 2 * limits.world_maps_per_s), now)
        self.last_s = now
        self.tail_replaceable = False  # the last queued item is a streaming observation a newer one may replace


class Inbox(Generic[Item]):
    """Per-source FIFOs served round robin; ``offer`` from any thread, ``take`` from the loop alone."""

    IDLE_SOURCE_S = 5.0  # an empty source's buckets are forgotten after this long (world ids are the sender's)

    def __init__(self, limits: InboxLimits) -> None:
        self.limits = limits
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._sources: OrderedDict[str, _Source[Item]] = OrderedDict()  # round-robin order: next to serve first
        self._messages = 0
        self._bytes = 0
        self.refused: dict[str, int] = {}  # reason -> count, for stats
        self._next_prune_s = 0.0
        self._woken = False

    def __len__(self) -> int:
        return self._messages

    @property
    def queued_bytes(self) -> int:
        return self._bytes

    def offer(
        self,
        source: str,
        nbytes: int,
        make: Callable[[], Item],
        replaceable: bool = False,
        exempt: bool = False,
        costly: bool = False,
    ) -> Admission:
        """Queue ``make()`` for ``source`` if its quotas and the inbox's caps allow; else the reason it is refused.
        ``make`` (which copies the payload out of Zenoh) runs only for what is admitted.

        ``replaceable``: a streaming observation, which replaces the source's last queued item when that is one
        too. ``exempt``: not counted against the source's rates (liveliness changes, which carry no payload).
        ``costly``: a map, counted against the source's maps per second too."""
        limits = self.limits
        now = time.monotonic()
        with self._lock:
            state = self._sources.get(source)
            if state is None:
                if len(self._sources) >= limits.inbox_sources:
                    return self._refuse("inbox_sources")
                state = self._sources[source] = _Source(limits, now)
            state.last_s = now
            if nbytes > limits.max_message_bytes:
                return self._refuse("oversized")
            if replaceable and state.tail_replaceable and state.queue:
                _, old_bytes = state.queue[-1]
                if self._bytes - old_bytes + nbytes > limits.inbox_bytes:
                    return self._refuse("inbox_bytes")
                if not exempt and not (state.messages.take(1, now) and state.bytes.take(nbytes, now)):
                    return self._refuse("source_rate")
                state.queue[-1] = (make(), nbytes)
                self._bytes += nbytes - old_bytes
                return ADMITTED
            if not exempt:
                if len(state.queue) >= limits.world_pending:
                    return self._refuse("source_pending")
                if not state.messages.take(1, now) or not state.bytes.take(nbytes, now):
                    return self._refuse("source_rate")
                if costly and not state.maps.take(1, now):
                    return self._refuse("source_maps")
            if self._messages >= limits.inbox_messages:
                return self._refuse("inbox_messages")
            if self._bytes + nbytes > limits.inbox_bytes:
                return self._refuse("inbox_bytes")
            state.queue.append((make(), nbytes))
            state.tail_replaceable = replaceable
            self._messages += 1
            self._bytes += nbytes
            self._ready.notify()
            return ADMITTED

    def _refuse(self, reason: str) -> Admission:
        self.refused[reason] = self.refused.get(reason, 0) + 1
        return Admission(reason)

    def notify(self) -> None:
        """Wake a ``wait`` (something beside the queues needs the loop: a presence change)."""
        with self._lock:
            self._woken = True
            self._ready.notify()

    def wait(self, timeout_s: float) -> bool:
        """Until something is queued (True), ``notify`` is called or ``timeout_s`` passes (False)."""
        with self._lock:
            if not self._messages and not self._woken:
                self._ready.wait(timeout_s)
            self._woken = False
            return self._messages > 0

    def take_round(self) -> list[Item]:
        """One item of every source with something queued, in round-robin order (an empty list when idle)."""
        taken: list[Item] = []
        now = time.monotonic()
        with self._lock:
            for name in list(self._sources):
                state = self._sources[name]
                if state.queue:
                    item, nbytes = state.queue.popleft()
                    if not state.queue:
                        state.tail_replaceable = False
                    taken.append(item)
                    self._messages -= 1
                    self._bytes -= nbytes
                    self._sources.move_to_end(name)
            if now >= self._next_prune_s:
                self._next_prune_s = now + 1.0
                idle = [n for n, s in self._sources.items() if not s.queue and now - s.last_s > self.IDLE_SOURCE_S]
                for name in idle:
                    del self._sources[name]
        return taken

    def clear(self) -> int:
        """Drop everything queued (a stopping server); returns how many items were dropped."""
        with self._lock:
            dropped = self._messages
            self._sources.clear()
            self._messages = self._bytes = 0
            return dropped
