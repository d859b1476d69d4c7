"""The server's per-world controller cost: ``pure_pursuit`` and ``TrajectoryController.compute`` per call, on plans
shaped like the planners' (12 waypoints, straight to curved, 0-20 m/s), in this process.

``--baseline-tree DIR`` loads DIR's ``dynamics/controller.py`` beside this tree's and times both alternately in
the same process (the best of ``--repeats`` each), printing old, new and old/new; it also counts the plans whose
look-ahead points differ between the two, and by how much at most.

    python bench/bench_controller.py --baseline-tree /tmp/base --plans 64 --calls 200 --repeats 5
"""

import argparse
import importlib.util
import json
import sys
import timeit
from pathlib import Path
from types import ModuleType

import numpy as np

import dynamics.controller as current
from dynamics import Environment, VehicleParams, VehicleState
from model.files import atomic_write


def plans(count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    times = np.arange(1, 13) * 0.1
    out = []
    for speed, curvature in zip(rng.uniform(0.0, 20.0, count), rng.normal(0.0, 0.05, count), strict=True):
        x = speed * times
        out.append(np.stack([x, 0.5 * curvature * x**2, np.arctan(curvature * x)], axis=1))
    return out


def load_controller(tree: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location("baseline_controller", tree / "dynamics" / "controller.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def per_call_us(module: ModuleType, what: str, cases: list[np.ndarray], calls: int) -> float:
    state, params, env = VehicleState(speed_mps=10.0), VehicleParams(), Environment()
    gains, controller = module.ControllerGains(), module.TrajectoryController()

    def steer_only() -> None:
        for w in cases:
            module.pure_pursuit(w, state, params, gains)

    def whole() -> None:
        for w in cases:
            controller.compute(w, state, params, env, 0.1)

    run = steer_only if what == "pure_pursuit" else whole
    return timeit.timeit(run, number=calls) / (calls * len(cases)) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plans", type=int, default=64)
    parser.add_argument("--calls", type=int, default=200, help="passes over the plans per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline-tree", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    cases = plans(args.plans)
    modules = {"new": current, **({"old": load_controller(args.baseline_tree)} if args.baseline_tree else {})}
    report: dict = {"benchmark": "controller", "plans": args.plans, "calls": args.calls, "repeats": args.repeats}
    for what in ("pure_pursuit", "TrajectoryController.compute"):
        best = {name: float("inf") for name in modules}
        for _ in range(args.repeats):
            for name, module in modules.items():  # alternately, so that both see the same load
                best[name] = min(best[name], per_call_us(module, what, cases, args.calls))
        report[what] = best
        line = f"{what}: new {best['new']:.1f} us per call"
        if "old" in best:
            line += f", old {best['old']:.1f} us ({best['old'] / best['new']:.2f}x)"
        print(f"{line}; best of {args.repeats} x {args.calls * args.plans} calls", flush=True)
    if "old" in modules:
        old = modules["old"]
        gaps = [
            float(np.max(np.abs(old.lookahead_point(w, (-1.4, 0.0), d) - current.lookahead_point(w, (-1.4, 0.0), d))))
            for w in cases
            for d in (3.0, 6.0, 12.0)
        ]
        report["lookahead_differs"] = {"count": sum(g > 0 for g in gaps), "of": len(gaps), "max_m": max(gaps)}
        print(f"look-ahead points that differ: {report['lookahead_differs']}")
    if args.json:
        atomic_write(args.json, json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
