"""Soak a real server: W worlds stepping for M minutes, each leaving after a random number of steps and a
new one joining in its place.

Reports lost actions (steps that got no reply the first time), late actions (over --late-ms), refusals,
server RSS after the warm-up and at the end, and the state the server still holds once every world
has left (it should hold none).

    python bench/soak.py --worlds 32 --minutes 10 --json out/soak.json
"""

import argparse
import json
import random
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bcssn_sim.run.processes import constant_velocity_serve_command, start_server  # noqa: E402
from bench.fuzz_server import rss_mb  # noqa: E402
from bridge.client import WorldClient, discover_servers  # noqa: E402
from bridge.endpoints import free_endpoint  # noqa: E402
from bridge.session import open_session  # noqa: E402
from unity_protocol.codec import decode  # noqa: E402
from unity_protocol.errors import ProtocolError  # noqa: E402
from unity_protocol.messages import WorldHello  # noqa: E402
from world.probe import probe_map, probe_observation  # noqa: E402


class Tally:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.latencies_ms: list[float] = []
        self.steps = self.lost = self.refused = self.failed = self.sessions = 0

    def add(self, **counts: int) -> None:
        with self.lock:
            for name, value in counts.items():
                setattr(self, name, getattr(self, name) + value)


def world_slot(slot: int, endpoint: str, until: float, tally: Tally, seed: int, pause_s: float) -> None:
    """One slot: a world joins, steps a random while, leaves; the next one takes its place, until ``until``."""
    rng = random.Random(seed * 1000 + slot)
    generation = 0
    while time.monotonic() < until:
        world_id = f"soak-{slot}-{generation}"
        generation += 1
        try:
            with WorldClient(WorldHello(world_id=world_id), connect=[endpoint], reconnect_deadline_s=30.0) as world:
                world.send_map(probe_map(world_id))
                for step in range(rng.randrange(50, 400)):
                    if time.monotonic() >= until:
                        break
                    started = time.perf_counter()
                    try:
                        world.step(probe_observation(world_id, step))
                    except ProtocolError:
                        tally.add(refused=1)
                    latency = (time.perf_counter() - started) * 1e3
                    with tally.lock:
                        tally.latencies_ms.append(latency)
                        tally.steps += 1
                    time.sleep(pause_s)
                tally.add(lost=world.unanswered, sessions=1)
        except Exception:  # noqa: BLE001 - a soak counts failures, it does not stop at the first
            tally.add(failed=1)


def server_load(endpoint: str) -> int:
    session = open_session("client", connect=[endpoint])
    try:
        infos = [decode(r.ok.payload.to_bytes()) for r in discover_servers(session, 2.0) if r.ok is not None]
    finally:
        session.close()
    return sum(info.worlds for info in infos)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", type=int, default=32)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--warmup-s", type=float, default=20.0)
    parser.add_argument("--pause-ms", type=float, default=50.0, help="between a world's steps (a 20 Hz world)")
    parser.add_argument("--late-ms", type=float, default=1000.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    endpoint = free_endpoint()
    server, _ = start_server(constant_velocity_serve_command(endpoint), cwd=REPO)
    try:
        tally = Tally()
        start = time.monotonic()
        until = start + args.warmup_s + 60 * args.minutes
        threads = [
            threading.Thread(
                target=world_slot, args=(i, endpoint, until, tally, args.seed, args.pause_ms / 1e3), daemon=True
            )
            for i in range(args.worlds)
        ]
        for thread in threads:
            thread.start()
        time.sleep(args.warmup_s)
        rss_start, steps_at_start = rss_mb(server.pid), tally.steps
        for thread in threads:
            thread.join()
        rss_end = rss_mb(server.pid)
        time.sleep(2.0)  # liveliness: the last worlds' tokens reach the server
        left = server_load(endpoint)
        alive = server.poll() is None
    finally:
        server.terminate()
        server.wait(30)
    latencies = np.asarray(tally.latencies_ms)
    report = {
        "worlds": args.worlds,
        "minutes": args.minutes,
        "world_sessions": tally.sessions,
        "steps": tally.steps,
        "steps_after_warmup": tally.steps - steps_at_start,
        "steps_per_s": round(tally.steps / (time.monotonic() - start), 1),
        "lost_actions": tally.lost,
        "late_actions": int((latencies > args.late_ms).sum()),
        "refused": tally.refused,
        "failed_sessions": tally.failed,
        "latency_ms": {
            "p50": round(float(np.percentile(latencies, 50)), 2),
            "p99": round(float(np.percentile(latencies, 99)), 2),
            "max": round(float(latencies.max()), 1),
        },
        "server_rss_mb": {
            "after_warmup": round(rss_start, 1),
            "end": round(rss_end, 1),
            "growth_percent": round(100 * (rss_end - rss_start) / rss_start, 1),
        },
        "worlds_held_after_all_left": left,
        "server_alive": alive,
    }
    print(json.dumps(report, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if alive and tally.lost == 0 and left == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
