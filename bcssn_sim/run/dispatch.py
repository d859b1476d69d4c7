"""Episodes of one evaluation spread over world processes, dispatched one at a time to whichever world is
free, so that the outcome of episode i (a function of i alone) does not depend on how many worlds ran.

The eval process talks to each world process (``bcssn-sim world --episodes-from-stdin``) over its pipes,
one JSON line per message: episode ids go in on stdin, ``WorkerMessage`` lines come back on stdout.

Which episodes count: with a fixed number, ids 0 .. N-1. With a mileage target, ids are handed out in
order and the run stops at the shortest completed prefix 0 .. K-1 whose miles reach the target; episodes
finished beyond K are discarded (and counted), so K depends only on the episodes' outcomes.

A world process that dies takes its in-flight episodes with it, and an episode can fail in a world (the
server went away): each is re-run once, and listed as missing when that fails too or no process is left.
Once one is missing no new episode starts (the run cannot be complete); the episodes not run are missing
too. Nothing is dropped silently.
"""

import queue
import subprocess
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Literal

from pydantic import BaseModel, Field, TypeAdapter

from model.evaluation.episodes import EpisodeMetrics


class EpisodeDone(BaseModel):
    kind: Literal["done"] = "done"
    metrics: EpisodeMetrics


class EpisodeFailed(BaseModel):
    kind: Literal["failed"] = "failed"
    episode_id: int
    error: str
    server_gone: bool = False  # the world gave up waiting for a server (its retry deadline passed)


WorkerMessage = Annotated[EpisodeDone | EpisodeFailed, Field(discriminator="kind")]
WORKER_MESSAGE = TypeAdapter(WorkerMessage)


@dataclass
class EpisodeTarget:
    """Either ``episodes`` (ids 0 .. episodes - 1) or ``miles`` (shortest completed prefix reaching them),
    ``max_episodes`` bounding the latter."""

    episodes: int | None = None
    miles: float | None = None
    max_episodes: int = 100_000

    def __post_init__(self) -> None:
        if (self.episodes is None) == (self.miles is None):
            raise ValueError("give exactly one of episodes and miles")
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.miles is not None and not self.miles > 0:
            raise ValueError(f"miles must be > 0, got {self.miles}")

    @property
    def limit(self) -> int:
        return self.episodes if self.episodes is not None else self.max_episodes


@dataclass
class DispatchOutcome:
    episodes: list[EpisodeMetrics]  # the counted ones, in id order
    rerun: list[int]
    missing: list[int]
    beyond_target: int
    target_met: bool
    errors: list[str]


@dataclass
class _Worker:
    process: subprocess.Popen
    slots: int
    in_flight: set[int] = field(default_factory=set)
    alive: bool = True


class Dispatcher:
    """Runs ``target``'s episodes on ``processes`` (each with ``slots[k]`` worlds); ``on_episode`` sees
    every finished episode (progress)."""

    def __init__(
        self,
        processes: list[subprocess.Popen],
        slots: list[int],
        target: EpisodeTarget,
        on_episode: Callable[[EpisodeMetrics], None] = lambda _: None,
        finished: Sequence[EpisodeMetrics] = (),
    ) -> None:
        """``finished``: episodes 0 .. K-1 of an earlier part of this run (eval --resume); ids from K on are run."""
        if [m.episode_id for m in finished] != list(range(len(finished))):
            raise ValueError("finished episodes must be the ids 0 .. K-1 in order")
        self.workers = [_Worker(p, n) for p, n in zip(processes, slots, strict=True)]
        self.target = target
        self.on_episode = on_episode
        self._events: queue.Queue[tuple[int, EpisodeDone | EpisodeFailed | None]] = queue.Queue()
        self._done: dict[int, EpisodeMetrics] = {m.episode_id: m for m in finished}
        self._retry: list[int] = []
        self._tries: dict[int, int] = {}
        self._missing: set[int] = set()
        self._next = len(finished)
        self._errors: list[str] = []

    def run(self) -> DispatchOutcome:
        for index, worker in enumerate(self.workers):
            threading.Thread(target=self._read, args=(index, worker.process), daemon=True).start()
        self._fill()
        while self._busy():
            index, message = self._events.get()
            if message is None:
                self._lost(index)
            elif isinstance(message, EpisodeDone):
                self.workers[index].in_flight.discard(message.metrics.episode_id)
                self._done[message.metrics.episode_id] = message.metrics
                self.on_episode(message.metrics)
            else:
                self.workers[index].in_flight.discard(message.episode_id)
                self._errors.append(f"episode {message.episode_id}: {message.error}")
                self._failed(message.episode_id)
            self._fill()
        self._stop_all()
        return self._outcome()

    # scheduling ------------------------------------------------------------------------------------
    def _counted(self) -> int | None:
        """K once the target is met: the number of counted episodes (ids 0 .. K-1); None before. A missing
        episode counts as finished with no miles (it is reported, and the run fails)."""
        settled = self._settled_prefix()
        if self.target.episodes is not None:
            return self.target.episodes if settled >= self.target.episodes else None
        assert self.target.miles is not None  # a target holds exactly one of episodes and miles
        miles = 0.0
        for i in range(settled):
            miles += self._done[i].miles if i in self._done else 0.0
            if miles >= self.target.miles:
                return i + 1
        return self.target.limit if settled >= self.target.limit else None

    def _settled_prefix(self) -> int:
        k = 0
        while k < self.target.limit and (k in self._done or k in self._missing):
            k += 1
        return k

    def _busy(self) -> bool:
        if self._counted() is not None:
            return False
        alive = [w for w in self.workers if w.alive]
        if not alive:
            return False
        return any(w.in_flight for w in alive) or bool(self._retry) or self._may_start_new()

    def _may_start_new(self) -> bool:
        """No new episode once one is missing: the run cannot be complete any more (and a dead server would
        otherwise fail every episode of a mileage target in turn)."""
        return self._next < self.target.limit and not self._missing

    def _fill(self) -> None:
        if self._counted() is not None:
            return
        for worker in self.workers:
            while worker.alive and len(worker.in_flight) < worker.slots:
                episode = self._take()
                if episode is None:
                    return
                worker.in_flight.add(episode)
                assert worker.process.stdin is not None  # the worker processes are started with stdin=PIPE
                try:
                    worker.process.stdin.write(f"{episode}\n")
                    worker.process.stdin.flush()
                except OSError:  # it died: its reader reports the end, and this episode goes back
                    break

    def _take(self) -> int | None:
        if self._retry:
            return self._retry.pop(0)
        if not self._may_start_new():
            return None
        self._next += 1
        return self._next - 1

    def _failed(self, episode: int) -> None:
        self._tries[episode] = self._tries.get(episode, 0) + 1
        if self._tries[episode] > 1:
            self._missing.add(episode)
        else:
            self._retry.append(episode)
            self._retry.sort()

    def _lost(self, index: int) -> None:
        worker = self.workers[index]
        worker.alive = False
        code = worker.process.wait()
        if worker.in_flight:
            self._errors.append(
                f"world process {index} (pid {worker.process.pid}) exited with code {code} running "
                f"episodes {sorted(worker.in_flight)}"
            )
        for episode in sorted(worker.in_flight):
            self._failed(episode)
        worker.in_flight.clear()

    # pipes -------------------------------------------------------------------------------------------
    def _read(self, index: int, process: subprocess.Popen) -> None:
        assert process.stdout is not None  # started with stdout=PIPE
        for line in process.stdout:
            try:
                self._events.put((index, WORKER_MESSAGE.validate_json(line)))
            except ValueError:  # a stray line (a library printing) is not a message
                continue
        self._events.put((index, None))

    def _stop_all(self) -> None:
        """Close every stdin (a world stops once its current episode ends); kill those still running
        episodes that no longer count."""
        for worker in self.workers:
            if worker.process.stdin and not worker.process.stdin.closed:
                try:
                    worker.process.stdin.close()
                except OSError:
                    pass
            if worker.in_flight and worker.process.poll() is None:
                worker.process.terminate()
        for worker in self.workers:
            try:
                worker.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                worker.process.kill()
                worker.process.wait()

    def _outcome(self) -> DispatchOutcome:
        counted = self._counted()
        target_met = counted is not None
        if counted is None:  # every world process is gone: all that was handed out and not finished is missing
            counted = self.target.episodes if self.target.episodes is not None else self._settled_prefix()
            handed_out = {*self._retry, *self._tries, *(i for w in self.workers for i in w.in_flight)}
            self._missing.update(i for i in range(counted) if i not in self._done)
            self._missing.update(i for i in handed_out if i not in self._done)
        return DispatchOutcome(
            episodes=[self._done[i] for i in range(counted) if i in self._done],
            rerun=sorted(i for i in self._tries if i in self._done and i < counted),
            missing=sorted(self._missing),
            beyond_target=sum(1 for i in self._done if i >= counted),
            target_met=target_met and not self._missing,
            errors=self._errors,
        )


def encode_message(message: EpisodeDone | EpisodeFailed) -> str:
    """One line of a world process's stdout."""
    return message.model_dump_json() + "\n"
