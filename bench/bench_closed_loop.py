"""Closed-loop transport benchmark: step latency and throughput over Zenoh, server and worlds in separate processes.

For 1, 4 and 16 worlds (each its own process, spawn start method) against one server process, every
world steps lockstep observations of a straight road for a fixed time. Reports per-step round-trip
latency (p50/p99, measured by the world) and aggregate steps/s; the 4- and 16-world throughputs are
also given as ratios to the 1-world figure measured in the same run. Then one world against a server
that records the session to Rerun, against the same server without recording: the latency cost of
recording and the recording's bytes per step.

    python bench/bench_closed_loop.py --seconds 10 --json out/bench_closed_loop.json
"""

import argparse
import json
import multiprocessing as mp
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

T = TypeVar("T")


def _world_worker(endpoint: str, world_id: str, seconds: float, start_at: float, out: "mp.Queue") -> None:
    from bridge.client import WorldClient
    from unity_protocol.messages import WorldHello
    from world.probe import probe_map, probe_observation

    latencies = []
    with WorldClient(WorldHello(world_id=world_id), connect=[endpoint]) as client:
        client.send_map(probe_map(world_id))
        time.sleep(max(0.0, start_at - time.time()))
        stop_at, step = time.time() + seconds, 0
        while time.time() < stop_at:
            obs = probe_observation(world_id, step)
            started = time.perf_counter()
            client.step(obs)
            latencies.append((time.perf_counter() - started) * 1e3)
            step += 1
    out.put(latencies)


def run_worlds(endpoint: str, worlds: int, seconds: float) -> dict:
    ctx = mp.get_context("spawn")  # fork after zenoh.open deadlocks
    out = ctx.Queue()
    start_at = time.time() + 3.0 + 0.3 * worlds  # let every process start and connect first
    processes = [
        ctx.Process(target=_world_worker, args=(endpoint, f"bench-{worlds}-{i}", seconds, start_at, out))
        for i in range(worlds)
    ]
    for p in processes:
        p.start()
    latencies = np.concatenate([out.get(timeout=120 + seconds) for _ in processes])
    for p in processes:
        p.join()
    return {
        "worlds": worlds,
        "steps": int(latencies.size),
        "steps_per_s": latencies.size / seconds,
        "latency_ms": {"p50": float(np.percentile(latencies, 50)), "p99": float(np.percentile(latencies, 99))},
    }


def with_server(planner: str, server_args: list[str], work: Callable[[str], T]) -> T:
    """Run ``work(endpoint)`` against a fresh ``bcssn-sim serve`` process, then stop it."""
    from bcssn_sim.run.processes import cli_command, serving
    from bridge.endpoints import free_endpoint

    endpoint = free_endpoint()
    with serving(
        cli_command("serve", "--listen", endpoint, "--planner", planner, "--log-level", "WARNING", *server_args)
    ):
        return work(endpoint)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--worlds", default="1,4,16")
    parser.add_argument("--planner", default="constant-velocity")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = with_server(
            args.planner,
            ["--no-record"],
            lambda endpoint: [run_worlds(endpoint, int(n), args.seconds) for n in args.worlds.split(",")],
        )
        rrd = Path(tmp) / "bench.rrd"
        plain = with_server(args.planner, ["--no-record"], lambda endpoint: run_worlds(endpoint, 1, args.seconds))
        recorded = with_server(
            args.planner, ["--record", str(rrd)], lambda endpoint: run_worlds(endpoint, 1, args.seconds)
        )
        recording = {
            "without": plain,
            "with": recorded,
            "bytes_per_step": rrd.stat().st_size / recorded["steps"],
            "p50_ratio": recorded["latency_ms"]["p50"] / plain["latency_ms"]["p50"],
            "p99_ratio": recorded["latency_ms"]["p99"] / plain["latency_ms"]["p99"],
        }
    base = results[0]["steps_per_s"]
    for r in results:
        r["throughput_vs_1_world"] = r["steps_per_s"] / base
        print(
            f"{r['worlds']:>3} worlds: {r['steps_per_s']:8.1f} steps/s ({r['throughput_vs_1_world']:.2f}x), "
            f"latency p50 {r['latency_ms']['p50']:.2f} ms p99 {r['latency_ms']['p99']:.2f} ms"
        )
    print(
        f"recording: latency p50 {plain['latency_ms']['p50']:.2f} -> {recorded['latency_ms']['p50']:.2f} ms "
        f"({recording['p50_ratio']:.2f}x), "
        f"p99 {plain['latency_ms']['p99']:.2f} -> {recorded['latency_ms']['p99']:.2f} ms "
        f"({recording['p99_ratio']:.2f}x), {recording['bytes_per_step'] / 1024:.1f} KiB per step"
    )
    report = {
        "benchmark": "closed_loop",
        "planner": args.planner,
        "seconds": args.seconds,
        "cpus": mp.cpu_count(),
        "results": results,
        "recording": recording,
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
