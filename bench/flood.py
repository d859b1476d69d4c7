"""Flood a real server from one valid client and measure what a victim world sees (issue 32).

A ``bcssn-sim serve`` child (constant-velocity planner, no recording); a victim world steps in lockstep all the
time; for each flood kind, one attacker session (a world that said hello, on its own keys) floods for --seconds.
Per kind: the victim's step latency p50 / p99 and its lost steps (no reply the first time) during the flood, and
the server's RSS before, at its highest during, right after and 30 s after (and how long it took to come back
within 10 % of before). One JSON.

    python bench/flood.py --seconds 10 --json out/flood.json
"""

import argparse
import json
import sys
import threading
import time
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


def percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="each flood's length")
    parser.add_argument("--settle", type=float, default=30.0, help="how long RSS may take to come back")
    parser.add_argument("--only", nargs="*", help="flood kinds to run (default: all)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    endpoint = free_endpoint()
    server, ready = start_server(constant_velocity_serve_command(endpoint))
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
                figures = {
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
                results["floods"][kind] = figures  # type: ignore[index]
                print(kind, json.dumps(figures), flush=True)
        victim.stop.set()
        victim.join(timeout=30)
        victim.world.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
