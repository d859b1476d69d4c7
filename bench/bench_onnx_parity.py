"""Does ``--planner onnx`` on our own export drive the same episodes as ``--planner bcssn``?

The shipped BCSSN is exported with ``bcssn-sim export``'s function; then the same episodes of the suite
(seeds SEED.., dynamic ego, through a real server and WorldClient over Zenoh on loopback, as ``eval``
runs them) are driven by: ``bcssn`` (torch, the server's default backend), NetworkPlanner with the
onnxruntime backend (the same checkpoint exported in memory), and ``onnx`` on the exported file. Each
episode's outcome (steps, collisions by type, miles) is compared with bcssn's; the planners' plans on
the episodes' first frames give the size of the float differences.

    python bench/bench_onnx_parity.py --episodes 30 --json out/bench_onnx_parity.json
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def drive(planner, episodes: int, seed: int) -> list[dict]:
    """The episodes' metrics with ``planner`` behind a real server, the world in this process."""
    from bcssn_sim.run.worlds import run_episodes
    from bridge.client import WorldClient
    from bridge.endpoints import free_endpoint
    from server.server import Server
    from server.settings import ServerSettings
    from unity_protocol.messages import VehicleParams, WorldHello
    from world.ego import EGO_MODELS
    from world.scenarios import suite_schedule
    from world.sim import MockWorld

    endpoint, vehicle = free_endpoint(), VehicleParams()
    world = MockWorld(vehicle, EGO_MODELS["dynamic"](vehicle))
    settings = ServerSettings(listen=[endpoint], planner=planner.name, planner_budget_ms=0.0)
    with (
        Server(settings, planner),
        WorldClient(WorldHello(world_id="parity", vehicle=vehicle), connect=[endpoint]) as client,
    ):
        metrics = run_episodes(client, world, suite_schedule("all", episodes, seed), progress=True)
    return [
        {
            "scenario": m.scenario,
            "seed": m.seed,
            "steps": m.steps,
            "miles": m.miles,
            "collisions": {t.value: n for t, n in m.collisions.items()},
        }
        for m in metrics
    ]


def first_frame_plans(planners: dict, episodes: int, seed: int) -> dict[str, np.ndarray]:
    from bridge.convert import road_map_from_message
    from model.planners.base import planning_input
    from world.loop import LOCAL_WORLD_ID
    from world.scenarios import suite_schedule
    from world.sim import MockWorld

    world, batch = MockWorld(), []
    for episode_id, (scenario, episode_seed) in enumerate(suite_schedule("all", episodes, seed)):
        world.reset(scenario, episode_seed, episode_id)
        batch.append(
            planning_input(planners["bcssn"], world.scene(), road_map_from_message(world.map_message(LOCAL_WORLD_ID)))
        )
    return {name: planner.plan(batch) for name, planner in planners.items()}


def compare(reference: list[dict], other: list[dict]) -> dict:
    differ = [
        i
        for i, (a, b) in enumerate(zip(reference, other, strict=True))
        if a["steps"] != b["steps"] or a["collisions"] != b["collisions"]
    ]
    miles = [abs(a["miles"] - b["miles"]) / max(a["miles"], 1e-12) for a, b in zip(reference, other, strict=True)]
    return {
        "episodes": len(reference),
        "outcomes_differ": len(differ),
        "differing_episodes": differ,
        "identical_episodes": sum(a == b for a, b in zip(reference, other, strict=True)),
        "max_relative_miles_difference": max(miles),
        "collisions": total_collisions(other),
    }


def total_collisions(run: list[dict]) -> int:
    return sum(sum(episode["collisions"].values()) for episode in run)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    from model.files import atomic_write
    from model.networks import load_checkpoint
    from model.networks.onnx_export import checkpoint_metadata, export_onnx
    from model.planners.learned import NetworkPlanner, default_checkpoint_path
    from model.planners.registry import make_planner

    with tempfile.TemporaryDirectory() as directory:
        model, info = load_checkpoint(default_checkpoint_path())
        path = export_onnx(model, Path(directory) / "bcssn.onnx", checkpoint_metadata(info))
        planners = {
            "bcssn": make_planner("bcssn"),
            "bcssn-onnxruntime-backend": NetworkPlanner(default_checkpoint_path(), backend="onnxruntime"),
            "onnx-export": make_planner("onnx", path),
        }
    plans = first_frame_plans(planners, args.episodes, args.seed)
    runs = {name: drive(planner, args.episodes, args.seed) for name, planner in planners.items()}
    result = {
        "episodes": args.episodes,
        "seed": args.seed,
        "bcssn_collisions": total_collisions(runs["bcssn"]),
        "against_bcssn": {},
        "runs": runs,
    }
    for name in ("bcssn-onnxruntime-backend", "onnx-export"):
        figures = compare(runs["bcssn"], runs[name])
        figures["max_abs_plan_difference_first_frames"] = float(np.abs(plans[name] - plans["bcssn"]).max())
        figures["max_abs_plan_difference_vs_onnxruntime_backend"] = float(
            np.abs(plans[name] - plans["bcssn-onnxruntime-backend"]).max()
        )
        figures["identical_to_onnxruntime_backend"] = compare(runs["bcssn-onnxruntime-backend"], runs[name])[
            "identical_episodes"
        ]
        result["against_bcssn"][name] = figures
        print(
            f"{name}: {figures['outcomes_differ']} of {figures['episodes']} episodes differ in steps or collisions "
            f"from bcssn (torch), {figures['identical_episodes']} bit-identical; max relative miles difference "
            f"{figures['max_relative_miles_difference']:.2e}; max |plan difference| on first frames "
            f"{figures['max_abs_plan_difference_first_frames']:.2e} m/rad (vs the onnxruntime backend "
            f"{figures['max_abs_plan_difference_vs_onnxruntime_backend']:.2e}, "
            f"{figures['identical_to_onnxruntime_backend']} episodes bit-identical to it); "
            f"collisions {figures['collisions']} "
            f"vs {result['bcssn_collisions']}"
        )
    if args.json:
        atomic_write(args.json, (json.dumps(result, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
