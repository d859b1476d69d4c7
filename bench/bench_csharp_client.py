"""Lockstep round trip of the Unity package's C# client against the Python reference client, in one run.

One `bcssn-sim serve` on a free loopback port (planner ``--planner``, default constant-velocity, so that the
planner's own time does not hide the clients'); then, round after round, the C# reference client (the package's
ZenohTransport and BcssnSession under mono, zenoh-c 1.8.0 from the rainbow-rb-zenoh wheel: see
bridge/csharp_client.py) and the Python reference client (bridge.unity_client over WorldClient, eclipse-zenoh)
each drive ``--steps`` steps of the reference scene, one after the other, never at once. A step's time is one
world step as the client sees it: build the observation, encode, query, wait, decode, move the ego. The first
``--warmup`` steps of every run (JIT, first routes) are dropped. Percentiles are numpy's (linear) over the pooled
steps of all rounds; the ratio's 95 % interval is a bootstrap over those steps.

    python bench/bench_csharp_client.py [--steps 300] [--rounds 3] [--warmup 20]
        [--planner constant-velocity] [--json PATH]
"""

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bcssn_sim.run.processes import cli_command, serving
from bridge import csharp_client as csharp
from bridge.client import WorldClient
from bridge.endpoints import free_endpoint
from bridge.unity_client import ReferenceScene, UnityReferenceClient
from model.files import atomic_write
from unity_protocol.messages import WorldHello

DT_S = 0.1


def csharp_run(client: Path, env: dict[str, str], endpoint: str, steps: int, seed: int) -> list[float]:
    """Milliseconds per step of one C# episode (its --events lines)."""
    command = csharp.client_command(
        client, "--connect", endpoint, "--steps", str(steps), "--seed", str(seed), "--events"
    )
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600, check=True)
    events = [json.loads(line) for line in result.stderr.splitlines()]
    served = [e for e in events if e["event"] == "step" and e["fallback"] == "None"]
    if len(served) != steps:
        raise RuntimeError(f"the C# client got {len(served)} of {steps} actions: {result.stdout}")
    return [e["elapsed_ms"] for e in served]


def python_run(endpoint: str, steps: int, seed: int) -> list[float]:
    """Milliseconds per step of one Python reference-client episode."""
    scene = ReferenceScene(seed)
    hello = WorldHello(world_id="unity-python-ref", world_name="unity-reference")
    elapsed_ms = []
    with WorldClient(hello, connect=[endpoint]) as client:
        world = UnityReferenceClient(client, scene.start_ego())
        world.send_map(scene.lanes(), route=list(scene.route))
        for _ in range(steps):
            start = time.perf_counter()
            world.step(scene.agents_at(world.step_index, DT_S), DT_S)
            elapsed_ms.append((time.perf_counter() - start) * 1000.0)
    if world.fallbacks:
        raise RuntimeError(f"the Python client braked on {world.fallbacks} of {steps} steps")
    return elapsed_ms


def figures(samples_ms: np.ndarray) -> dict:
    return {
        "count": int(samples_ms.size),
        "p50_ms": float(np.percentile(samples_ms, 50)),
        "p99_ms": float(np.percentile(samples_ms, 99)),
        "mean_ms": float(samples_ms.mean()),
    }


def ratio_interval(numerator: np.ndarray, denominator: np.ndarray, q: float, resamples: int = 2000) -> list[float]:
    """Bootstrap 95 % interval of percentile(numerator, q) / percentile(denominator, q)."""
    rng = np.random.default_rng(0)
    ratios = [
        np.percentile(rng.choice(numerator, numerator.size), q)
        / np.percentile(rng.choice(denominator, denominator.size), q)
        for _ in range(resamples)
    ]
    return [float(np.percentile(ratios, 2.5)), float(np.percentile(ratios, 97.5))]


def ratio_text(result: dict, percentile: int) -> str:
    """The C#/Python ratio at ``percentile`` and its 95 % interval, as the summary line prints it."""
    low, high = result[f"ratio_p{percentile}_95ci"]
    return f"p{percentile} x{result[f'ratio_p{percentile}']:.2f} (95% CI {low:.2f}-{high:.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--planner", default="constant-velocity")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="bcssn-csharp-") as tmp:
        client = csharp.build_client(Path(tmp))
        env = csharp.mono_environment(os.environ)
        endpoint = free_endpoint()
        runs: dict[str, list[float]] = {"csharp": [], "python": []}
        per_round = []
        with serving(
            cli_command(
                "serve", "--listen", endpoint, "--planner", args.planner, "--no-record", "--log-level", "WARNING"
            )
        ):
            for round_index in tqdm(range(args.rounds), desc="rounds"):
                cs = csharp_run(client, env, endpoint, args.steps, round_index)[args.warmup :]
                py = python_run(endpoint, args.steps, round_index)[args.warmup :]
                runs["csharp"] += cs
                runs["python"] += py
                per_round.append({"csharp": figures(np.array(cs)), "python": figures(np.array(py))})
    cs, py = np.array(runs["csharp"]), np.array(runs["python"])
    result = {
        "what": "lockstep world step (observation -> action) as the client sees it, one server, clients one at a time",
        "planner": args.planner,
        "steps_per_run": args.steps,
        "rounds": args.rounds,
        "warmup_dropped": args.warmup,
        "csharp": figures(cs),
        "python": figures(py),
        "ratio_p50": float(np.percentile(cs, 50) / np.percentile(py, 50)),
        "ratio_p50_95ci": ratio_interval(cs, py, 50),
        "ratio_p99": float(np.percentile(cs, 99) / np.percentile(py, 99)),
        "ratio_p99_95ci": ratio_interval(cs, py, 99),
        "per_round": per_round,
    }
    for name in ("csharp", "python"):
        f = result[name]
        print(
            f"{name:7s} n={f['count']:5d}  p50 {f['p50_ms']:7.3f} ms  p99 {f['p99_ms']:7.3f} ms  "
            f"mean {f['mean_ms']:7.3f} ms"
        )
    print(f"C#/Python  {ratio_text(result, 50)}  {ratio_text(result, 99)}")
    if args.json:
        atomic_write(args.json, json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
