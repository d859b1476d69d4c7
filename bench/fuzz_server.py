"""Fuzz a real server while a well-behaved world steps beside it.

Starts ``bcssn-sim serve`` (constant-velocity, no recording), drives one world in lockstep the whole
time, and sends N malformed messages per category (unity_protocol.fuzz) from a raw Zenoh session.
Prints, per category, the replies by error code and the unanswered queries; the stepping world's step
latency p50/p99 before, during and after; server RSS before and after; what the server logged.

    python bench/fuzz_server.py --per-category 3000 --json out/fuzz_server.json
"""

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bcssn_sim.run.processes import constant_velocity_serve_command, start_server  # noqa: E402
from bridge.client import WorldClient  # noqa: E402
from bridge.endpoints import free_endpoint  # noqa: E402
from bridge.session import open_session  # noqa: E402
from unity_protocol import keys  # noqa: E402
from unity_protocol.codec import decode, encode  # noqa: E402
from unity_protocol.fuzz import CATEGORIES, cases  # noqa: E402
from unity_protocol.messages import ErrorMessage, ServerInfo, WorldHello  # noqa: E402
from world.probe import probe_map, probe_observation  # noqa: E402


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS")) / 1024


class SteppingWorld(threading.Thread):
    """Steps one world in lockstep until stopped; records (time, latency ms) of each step."""

    def __init__(self, endpoint: str) -> None:
        super().__init__(daemon=True)
        self.endpoint, self.samples, self.failures = endpoint, [], 0
        self.halt = threading.Event()

    def run(self) -> None:
        with WorldClient(WorldHello(world_id="bystander"), connect=[self.endpoint]) as world:
            world.send_map(probe_map("bystander"))
            step = 0
            while not self.halt.is_set():
                started = time.perf_counter()
                try:
                    world.step(probe_observation("bystander", step))
                except Exception:  # noqa: BLE001 - counted: a bench reports, it does not stop
                    self.failures += 1
                self.samples.append((time.monotonic(), (time.perf_counter() - started) * 1e3))
                step += 1
                time.sleep(0.01)

    def latency(self, start: float, end: float) -> dict[str, float]:
        values = [ms for t, ms in self.samples if start <= t < end]
        if not values:
            return {"steps": 0}
        p50, p99 = np.percentile(values, [50, 99])
        return {"steps": len(values), "p50_ms": round(float(p50), 2), "p99_ms": round(float(p99), 2)}


def fuzz(endpoint: str, per_category: int, seed: int, timeout_s: float) -> dict[str, dict[str, int]]:
    session = open_session("client", connect=[endpoint])
    results: dict[str, dict[str, int]] = {name: {} for name in CATEGORIES}
    try:
        for leaf in ("hello", "map"):
            message = WorldHello(world_id="fuzz") if leaf == "hello" else probe_map("fuzz")
            list(session.get(keys.scoped("fuzz", None, leaf), payload=encode(message), timeout=timeout_s))
        (info,) = [decode(r.ok.payload.to_bytes()) for r in session.get(keys.SERVER_INFO, timeout=timeout_s) if r.ok]
        assert isinstance(info, ServerInfo)
        for case in cases(per_category, "fuzz", seed):
            answers = [
                r.ok.payload.to_bytes()
                for r in session.get(case.key(info.server_id), payload=case.payload, timeout=timeout_s)
                if r.ok is not None
            ]
            if not answers:
                outcome = "unanswered"
            else:
                message = case.decode_reply(answers[0])
                outcome = message.code.value if isinstance(message, ErrorMessage) else message.kind
            results[case.category][outcome] = results[case.category].get(outcome, 0) + 1
    finally:
        session.close()
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-category", type=int, default=3000, metavar="N")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--phase-seconds", type=float, default=10.0, help="length of the before and after phases")
    parser.add_argument("--timeout", type=float, default=10.0, help="per query, seconds")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--log", type=Path, help="keep the server's log here (grep it for Traceback)")
    args = parser.parse_args()

    endpoint = free_endpoint()
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "server.log"
        with open(log_path, "w") as log_file:
            server, _ = start_server(constant_velocity_serve_command(endpoint, "INFO"), stderr=log_file, cwd=REPO)
            try:
                world = SteppingWorld(endpoint)
                world.start()
                time.sleep(2.0)
                rss_before = rss_mb(server.pid)
                t0 = time.monotonic()
                time.sleep(args.phase_seconds)
                t1 = time.monotonic()
                results = fuzz(endpoint, args.per_category, args.seed, args.timeout)
                t2 = time.monotonic()
                time.sleep(args.phase_seconds)
                t3 = time.monotonic()
                world.halt.set()
                world.join(30)
                rss_after = rss_mb(server.pid)
                alive = server.poll() is None
            finally:
                server.terminate()
                server.wait(30)
        lines = log_path.read_text(errors="replace").splitlines()
        if args.log is not None:
            args.log.parent.mkdir(parents=True, exist_ok=True)
            args.log.write_text("\n".join(lines) + "\n")
    report = {
        "per_category": args.per_category,
        "seed": args.seed,
        "fuzz_seconds": round(t2 - t1, 1),
        "replies_by_category": results,
        "unanswered": sum(r.get("unanswered", 0) for r in results.values()),
        "bystander": {
            "before": world.latency(t0, t1),
            "during": world.latency(t1, t2),
            "after": world.latency(t2, t3),
            "failed_steps": world.failures,
        },
        "server_rss_mb": {"before": round(rss_before, 1), "after": round(rss_after, 1)},
        "server_alive": alive,
        "log": {
            "lines": len(lines),
            "bytes": sum(len(line) + 1 for line in lines),
            "longest_line": max((len(line) for line in lines), default=0),
            "tracebacks": sum(line.startswith("Traceback") for line in lines),
        },
    }
    for name, outcome in results.items():
        print(f"{name:<10} {' '.join(f'{code}={n}' for code, n in sorted(outcome.items()))}")
    print(json.dumps({k: v for k, v in report.items() if k != "replies_by_category"}, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if alive and report["unanswered"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
