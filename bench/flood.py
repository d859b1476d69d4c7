"""Flood a real server from one valid client and measure what a victim world sees (issue 32).

A ``bcssn-sim serve`` child (constant-velocity planner, no recording); a victim world steps in lockstep all the
time; for each flood kind, one attacker session (a world that said hello, on its own keys) floods for --seconds.
Per kind: the victim's step latency p50 / p99 and its lost steps (no reply the first time) during the flood, and
the server's RSS before, at its highest during, right after and 30 s after (and how long it took to come back
within 10 % of before). Then, per --stops kind, SIGTERM and SIGINT sent to a fresh server during that flood: how
long it took to exit. One JSON. --trace DIR runs the server under tracemalloc and reports, per flood, what Python
still holds after it (by line and traceback), the live objects by type, glibc's heap (mallinfo2) and the resident
memory by kind of mapping, before and after a malloc_trim.

    python bench/flood.py --seconds 10 --json out/flood.json
"""

import argparse
import ctypes
import gc
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
import tracemalloc
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bcssn_sim.run.processes import constant_velocity_serve_command, start_server  # noqa: E402
from bench.fuzz_server import rss_mb  # noqa: E402
from bridge.client import WorldClient  # noqa: E402
from bridge.endpoints import free_endpoint  # noqa: E402
from bridge.session import open_session  # noqa: E402
from unity_protocol import keys  # noqa: E402
from unity_protocol.codec import MAGIC, encode  # noqa: E402
from unity_protocol.messages import WorldHello  # noqa: E402
from world.probe import probe_map, probe_observation  # noqa: E402

ATTACKER = "attacker"
TRACED_SERVE = "--traced-serve"
"""``flood.py --traced-serve DIR SERVE_ARGS...``: the server child of ``--trace`` (tracemalloc on; each SIGUSR1
writes DIR/snapshot-N.pickle and the live objects by type to DIR/objects-N.json)."""


def traced_serve(directory: Path, argv: list[str]) -> int:
    from bcssn_sim.cli import main as cli_main

    tracemalloc.start(16)
    taken = [0]

    def snapshot(*_: object) -> None:
        gc.collect()
        n, taken[0] = taken[0], taken[0] + 1
        tracemalloc.take_snapshot().dump(str(directory / f"snapshot-{n}.pickle"))
        counts = Counter(type(o).__name__ for o in gc.get_objects())
        heap: dict[str, object] = {"rss_mb": rss_mb(os.getpid()), **mallinfo()}
        trim()
        heap["rss_after_malloc_trim_mb"] = rss_mb(os.getpid())
        heap["mappings_mb"] = mappings()
        (directory / f"objects-{n}.json").write_text(json.dumps({"heap": heap, **dict(counts.most_common(60))}))

    signal.signal(signal.SIGUSR1, snapshot)
    return cli_main(argv)


class _Mallinfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks")
    ] + [("keepcost", ctypes.c_size_t)]


def mallinfo() -> dict[str, float]:
    """glibc's heap in MB: sbrk'd and arena heaps (arena), of it in use / free, and direct mmaps (hblkhd)."""
    libc = ctypes.CDLL(None)
    if not hasattr(libc, "mallinfo2"):
        return {}
    libc.mallinfo2.restype = _Mallinfo2
    info = libc.mallinfo2()
    return {
        f"malloc_{name}_mb": round(getattr(info, field) / 2**20, 1)
        for name, field in (("heap", "arena"), ("used", "uordblks"), ("free", "fordblks"), ("mmapped", "hblkhd"))
    }


def mappings() -> dict[str, float]:
    """Resident MB by kind of mapping (/proc/self/smaps): the brk heap, glibc's thread arenas (anonymous, in
    64 MiB reservations), 1 MiB anonymous maps (pymalloc's arenas), other anonymous maps, files."""
    kinds: Counter[str] = Counter()
    kind = ""
    with open("/proc/self/smaps") as smaps:
        for line in smaps:
            fields = line.split()
            if "-" in fields[0] and not fields[0].endswith(":"):
                start, end = (int(x, 16) for x in fields[0].split("-"))
                name = fields[5] if len(fields) > 5 else ""
                size = end - start
                if name == "[heap]":
                    kind = "brk_heap"
                elif name.startswith("/"):
                    kind = "files"
                elif name:
                    kind = name
                elif size == 1 << 20:
                    kind = "anon_1MiB"
                elif start % (64 << 20) == 0 or size > (32 << 20):
                    kind = "anon_arena_64MiB"
                else:
                    kind = "anon_other"
            elif fields[0] == "Rss:":
                kinds[kind] += int(fields[1])
    return {k: round(v / 1024, 1) for k, v in kinds.most_common()}


def trim() -> None:
    ctypes.CDLL(None).malloc_trim(0)


class Tracer:
    """Snapshots of the traced server before and after a flood, and what grew between them."""

    def __init__(self, directory: Path, pid: int) -> None:
        self.directory, self.pid, self.taken = directory, pid, 0

    def take(self) -> int:
        n, self.taken = self.taken, self.taken + 1
        os.kill(self.pid, signal.SIGUSR1)
        path = self.directory / f"objects-{n}.json"
        deadline = time.monotonic() + 120
        while not path.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(0.5)
        return n

    def grown(self, before: int, after: int, top: int = 12) -> dict[str, object]:
        def load(n: int) -> tracemalloc.Snapshot:
            with open(self.directory / f"snapshot-{n}.pickle", "rb") as file:
                return pickle.load(file)  # noqa: S301 - our own child's snapshot

        old, new = load(before), load(after)
        by_line = new.compare_to(old, "lineno")
        by_trace = new.compare_to(old, "traceback")
        objects = [json.loads((self.directory / f"objects-{n}.json").read_text()) for n in (before, after)]
        return {
            "heap_before": objects[0].pop("heap"),
            "heap_after": objects[1].pop("heap"),
            "traced_mb_before": round(sum(s.size for s in old.statistics("filename")) / 2**20, 2),
            "traced_mb_after": round(sum(s.size for s in new.statistics("filename")) / 2**20, 2),
            "grown_by_line": [f"{s.size_diff / 1024:+.0f} kB {s.count_diff:+d} {s.traceback}" for s in by_line[:top]],
            "grown_by_traceback": [
                [f"{s.size_diff / 1024:+.0f} kB {s.count_diff:+d}", *s.traceback.format()[-12:]] for s in by_trace[:3]
            ],
            "objects_grown": {
                k: objects[1].get(k, 0) - objects[0].get(k, 0)
                for k in sorted(objects[1], key=lambda k: objects[0].get(k, 0) - objects[1].get(k, 0))[:15]
            },
        }


class Victim(threading.Thread):
    def __init__(self, endpoint: str) -> None:
        super().__init__(daemon=True)
        self.world = WorldClient(WorldHello(world_id="victim"), connect=[endpoint], reconnect_deadline_s=60.0)
        self.samples: list[tuple[float, float]] = []  # (time, latency ms)
        self.stop = threading.Event()

    def run(self) -> None:
        self.world.connect()
        self.world.send_map(probe_map("victim"))
        step = 0
        while not self.stop.is_set():
            began = time.monotonic()
            self.world.step(probe_observation("victim", step % 1000))
            self.samples.append((began, (time.monotonic() - began) * 1e3))
            step += 1

    def window(self, start: float, end: float) -> list[float]:
        return [ms for t, ms in self.samples if start <= t < end]


def header_of(nbytes: int) -> bytes:
    """A framed message whose JSON header is about ``nbytes`` (an observation with a huge unknown field)."""
    body = probe_observation(ATTACKER, 0).model_dump(mode="json", exclude={"kind"})
    body["padding"] = "x" * nbytes
    text = json.dumps({"type": "observation", "body": body, "arrays": []}).encode()
    return MAGIC + len(text).to_bytes(4, "little") + text


def big_map(target_bytes: int) -> bytes:
    road_map = probe_map(ATTACKER)
    lanes = road_map.lanes
    copies = max(1, target_bytes // max(1, len(encode(road_map))))
    return encode(road_map.model_copy(update={"lanes": lanes * copies}))


def floods() -> dict[str, Callable[[object, float], int]]:
    def small_observations(session, until: float) -> int:
        payload, sent = encode(probe_observation(ATTACKER, 0)), 0
        while time.monotonic() < until:
            for _ in range(200):
                session.put(keys.observation(ATTACKER), payload)
            sent += 200
        return sent

    def headers_4mb(session, until: float) -> int:
        payload, sent = header_of(4 * 1024 * 1024 - 4096), 0
        while time.monotonic() < until:
            session.put(keys.observation(ATTACKER), payload)
            sent += 1
        return sent

    def maps(session, until: float) -> int:
        payload, sent = big_map(370_000), 0
        while time.monotonic() < until:
            session.put(keys.map_(ATTACKER), payload)
            sent += 1
        return sent

    def puts_512mb(session, until: float) -> int:
        payload, sent = b"\0" * (512 * 1024 * 1024), 0
        while time.monotonic() < until and sent < 4:
            session.put(keys.observation(ATTACKER), payload)
            sent += 1
        return sent

    def hellos(session, until: float) -> int:
        sent = 0
        while time.monotonic() < until:
            handlers = [
                session.get(
                    keys.hello(f"{ATTACKER}-{sent + i}"), payload=encode(WorldHello(world_id=f"{ATTACKER}-{sent + i}"))
                )
                for i in range(50)
            ]
            for handler in handlers:
                list(handler)
            sent += 50
        return sent

    return {
        "small_observations": small_observations,
        "headers_4mb": headers_4mb,
        "maps_0.37mb": maps,
        "puts_512mb": puts_512mb,
        "hello_many_ids": hellos,
    }


def stop_during_flood(signum: signal.Signals, kind: str, flood_s: float) -> dict[str, object]:
    """A fresh server flooded with ``kind`` for ``flood_s``, then sent ``signum`` while the flood goes on: seconds
    from the signal to its exit (the goal: under 2 s whatever the backlog), and its exit code."""
    endpoint = free_endpoint()
    server, _ = start_server(constant_velocity_serve_command(endpoint))
    done = threading.Event()
    try:
        with open_session("client", connect=[endpoint]) as session:
            list(session.get(keys.hello(ATTACKER), payload=encode(WorldHello(world_id=ATTACKER)), timeout=5))
            flood = floods()[kind]

            def attack() -> None:
                while not done.is_set():
                    flood(session, time.monotonic() + 0.5)

            thread = threading.Thread(target=attack, daemon=True)
            thread.start()
            time.sleep(flood_s)
            began = time.monotonic()
            server.send_signal(signum)
            try:
                code: int | None = server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                code = None
            stopped_s = time.monotonic() - began
            done.set()
            thread.join(timeout=10)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    return {"flood": kind, "stop_s": round(stopped_s, 2), "exit_code": code}


def percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="each flood's length")
    parser.add_argument("--settle", type=float, default=30.0, help="how long RSS may take to come back")
    parser.add_argument("--only", nargs="*", help="flood kinds to run (default: all)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument(
        "--stops",
        nargs="*",
        default=["headers_4mb", "maps_0.37mb"],
        metavar="KIND",
        help="flood kinds during which SIGTERM and SIGINT stop a fresh server, timed (none: skip)",
    )
    parser.add_argument(
        "--trace",
        type=Path,
        metavar="DIR",
        help="run the server under tracemalloc and report what grew over each flood (snapshots kept in DIR); "
        "slower, so its latencies are not the server's",
    )
    args = parser.parse_args()
    endpoint = free_endpoint()
    command = constant_velocity_serve_command(endpoint)
    if args.trace is not None:
        args.trace.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, str(Path(__file__).resolve()), TRACED_SERVE, str(args.trace), *command[3:]]
    server, ready = start_server(command)
    tracer = Tracer(args.trace, server.pid) if args.trace is not None else None
    results: dict[str, object] = {"ready": ready, "seconds": args.seconds, "floods": {}}
    try:
        victim = Victim(endpoint)
        victim.start()
        time.sleep(3.0)
        with open_session("client", connect=[endpoint]) as session:
            list(session.get(keys.hello(ATTACKER), payload=encode(WorldHello(world_id=ATTACKER)), timeout=5))
            for kind, flood in floods().items():
                if args.only and kind not in args.only:
                    continue
                time.sleep(2.0)
                snapshot_before = tracer.take() if tracer is not None else 0
                before = rss_mb(server.pid)
                lost_before = victim.world.unanswered
                began = time.monotonic()
                peak = [before]
                sampling = threading.Event()

                def sample(peak: list[float] = peak, sampling: threading.Event = sampling) -> None:
                    while not sampling.wait(0.2):
                        peak.append(rss_mb(server.pid))

                sampler = threading.Thread(target=sample, daemon=True)
                sampler.start()
                sent = flood(session, began + args.seconds)
                ended = time.monotonic()
                sampling.set()
                sampler.join()
                right_after = rss_mb(server.pid)
                back_s = None
                while time.monotonic() - ended < args.settle:
                    if back_s is None and rss_mb(server.pid) <= before * 1.10:
                        back_s = time.monotonic() - ended
                    time.sleep(0.5)
                latencies = victim.window(began, ended + 1.0)
                figures: dict[str, object] = {
                    "attacker_messages": sent,
                    "victim_steps": len(latencies),
                    "victim_lost": victim.world.unanswered - lost_before,
                    "victim_p50_ms": percentile(latencies, 50),
                    "victim_p99_ms": percentile(latencies, 99),
                    "victim_max_ms": max(latencies) if latencies else None,
                    "rss_before_mb": round(before, 1),
                    "rss_peak_during_mb": round(max(peak), 1),
                    "rss_right_after_mb": round(right_after, 1),
                    "rss_after_settle_mb": round(rss_mb(server.pid), 1),
                    "rss_back_within_10pct_s": None if back_s is None else round(back_s, 1),
                }
                if tracer is not None:
                    figures["traced"] = tracer.grown(snapshot_before, tracer.take())
                results["floods"][kind] = figures  # type: ignore[index]
                print(kind, json.dumps(figures), flush=True)
        victim.stop.set()
        victim.join(timeout=30)
        victim.world.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    stops = results["stops"] = []
    for kind in args.stops:
        for signum in (signal.SIGTERM, signal.SIGINT):
            stop = {"signal": signum.name, **stop_during_flood(signum, kind, min(args.seconds, 5.0))}
            stops.append(stop)
            print("stop", json.dumps(stop), flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == TRACED_SERVE:
        raise SystemExit(traced_serve(Path(sys.argv[2]), sys.argv[3:]))
    raise SystemExit(main())
