"""Cost of recording: time per ``SessionRecorder.log_step`` and bytes per step of the .rrd.

Synthetic closed loop: an ego driving a straight four-lane road with 30 agents around it, a BEV raster
drawn like the project's rasterizer (black background, grey lanes, l5kit's yellow lane lines and
orange crosswalks, agents and ego in their channels) and, in the camera case, a 640x480 image.
Each step runs a stand-in for planning (native numpy code that releases the GIL, about ``--plan-ms``),
logs the step, then idles ``--world-ms`` as the server does while a lockstep world steps its
physics. The planning time is measured with and without a recorder, so that a recorder that got in
the way of planning (GIL, cores, memory bandwidth) shows there, not only in its own call. ``log_step``
only queues (the recorder's worker thread does the logging), so the figures that tell its cost are the
planning time beside it, the wall time of a round and ``close_ms`` (the worker catching up at the end).

``--baseline FILE``: also time another recorder module's ``SessionRecorder`` in the same run, e.g. the
single-file recorder before the package (``git show 01644ae:server/recording.py > /tmp/old_recording.py``),
whose ``log_step`` converted on the caller's thread and rendered images on a second one; with
``--baseline-queue FILE`` (``git show 01644ae:server/background_recorder.py``) wrapped, as the server
used it then, in that module's ``BackgroundRecorder`` (a third thread that called ``log_step``).

    python bench/bench_recording.py [--steps 300] [--rounds 3] [--plan-ms 10] [--world-ms 2]
        [--baseline FILE [--baseline-queue FILE]] [--json PATH]
"""

import argparse
import importlib.util
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from model.files import atomic_write
from server.recording import SessionRecorder
from unity_protocol import synthetic
from unity_protocol.messages import Action, AgentBox, CameraFrame, CollisionType, Observation

PIXELS_PER_M = 224 / 60.0  # a 60 m x 60 m raster
AGENTS = 30
FORCES_N = {"drive": 800.0, "brake": 0.0, "drag": 60.0, "rolling": 176.0, "grade": 0.0}


def synthetic_raster(step: int) -> np.ndarray:
    """(224, 224, 5) float32 in [0, 1], ego-centred, the road scrolling by 1 m per step."""
    shift_px = int(step * PIXELS_PER_M) % 224
    map_rgb = np.zeros((224, 224, 3), np.uint8)
    cv2.rectangle(map_rgb, (82, 0), (142, 223), (128, 128, 128), -1)
    for x in (82, 97, 112, 127, 142):
        for y in range(-shift_px % 30 - 30, 224, 30):
            cv2.line(map_rgb, (x, y), (x, y + 18), (255, 217, 82), 1, cv2.LINE_AA)
    crosswalk_y = (150 + shift_px) % 224
    cv2.rectangle(map_rgb, (82, crosswalk_y), (142, crosswalk_y + 10), (255, 117, 69), -1)
    agents = np.zeros((224, 224), np.uint8)
    rng = np.random.default_rng(0)
    for lane_x, offset in zip(rng.choice([89, 104, 119, 134], AGENTS), rng.uniform(0, 224, AGENTS), strict=True):
        y = int(offset + shift_px * 0.3) % 224
        cv2.rectangle(agents, (int(lane_x) - 3, y), (int(lane_x) + 3, y + 16), 255, -1)
    ego = np.zeros((224, 224), np.uint8)
    cv2.rectangle(ego, (101, 104), (107, 120), 255, -1)
    return np.dstack([agents, ego, map_rgb]).astype(np.float32) / 255.0


def synthetic_camera(step: int) -> CameraFrame:
    """A 640x480 forward view: sky and road gradients with boxes moving across."""
    image = np.zeros((480, 640, 3), np.uint8)
    image[:240] = np.linspace(200, 120, 240, dtype=np.uint8)[:, None, None]
    image[240:] = np.linspace(60, 110, 240, dtype=np.uint8)[:, None, None]
    for i in range(6):
        x = (step * 7 + i * 110) % 640
        cv2.rectangle(image, (x, 250 + 20 * i), (x + 60, 290 + 20 * i), (30 * i, 90, 200 - 20 * i), -1)
    return synthetic.forward_camera(step, image, focal_px=600)


def synthetic_step(step: int, camera: bool) -> tuple[Observation, Action, np.ndarray]:
    rng = np.random.default_rng(step)
    agents = [
        AgentBox(
            track_id=i,
            x_m=step + rng.uniform(-30, 30),
            y_m=rng.uniform(-6, 6),
            yaw_rad=0.0,
            length_m=4.5,
            width_m=1.9,
        )
        for i in range(AGENTS)
    ]
    collisions = [CollisionType.SIDE] if step % 200 == 99 else []
    obs = synthetic.observation("bench", 0, step, agents, collisions, synthetic_camera(step) if camera else None)
    act = synthetic.action(obs, drive_force_n=800.0, planner_latency_ms=5.0)
    return obs, act, synthetic_raster(step)


def plan_stand_in(work: np.ndarray, repeats: int) -> None:
    """CPU work in place of a planner's forward pass: one core of native code with the GIL released,
    like a torch forward pass (single-threaded here, so that its time is stable on a small machine)."""
    for _ in range(repeats):
        np.exp(work, out=work)
        np.log(work, out=work)


def calibrate_repeats(work: np.ndarray, plan_ms: float) -> int:
    plan_stand_in(work, 20)
    start = time.perf_counter()
    plan_stand_in(work, 200)
    return max(1, round(plan_ms / ((time.perf_counter() - start) * 1000 / 200)))


def percentiles_us(samples_s: list[float]) -> dict[str, float]:
    us = np.asarray(samples_s) * 1e6
    return {
        "mean": float(us.mean()),
        "p50": float(np.percentile(us, 50)),
        "p95": float(np.percentile(us, 95)),
        "p99": float(np.percentile(us, 99)),
        "max": float(us.max()),
    }


def load_module(path: Path, name: str) -> Any:
    """The Python module in ``path``, imported as ``name``."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def queued_baseline(recorder_class: type, queue_module: Any) -> type:
    """``recorder_class`` behind the old server's ``BackgroundRecorder`` (rasters given, so no scene needed)."""

    class Queued:
        def __init__(self, path: Path, name: str) -> None:
            self._queue = queue_module.BackgroundRecorder(recorder_class(path=path, name=name))

        def log_step(self, obs: Observation, act: Action, raster: np.ndarray, forces: dict[str, float]) -> None:
            self._queue.log_step(obs, act, raster, forces, None, None)

        def close(self) -> None:
            self._queue.close()

    return Queued


def run_round(
    steps: list[tuple[Observation, Action, np.ndarray]],
    recorder_class: type | None,
    path: Path,
    work: np.ndarray,
    repeats: int,
    world_s: float,
    samples: dict[str, list[float]],
) -> None:
    """Plan, log, idle for every step, appending to ``samples``; ``recorder_class`` None = no recorder."""
    started = time.perf_counter()
    recorder = recorder_class(path=path, name="bench") if recorder_class is not None else None
    for obs, act, raster in steps:
        start = time.perf_counter()
        plan_stand_in(work, repeats)
        planned = time.perf_counter()
        if recorder is not None:
            recorder.log_step(obs, act, raster, FORCES_N)
        samples["plan"].append(planned - start)
        samples["log_step"].append(time.perf_counter() - planned)
        time.sleep(world_s)
    closing = time.perf_counter()
    if recorder is not None:
        recorder.close()
    samples["close"].append(time.perf_counter() - closing)
    samples["round"].append(time.perf_counter() - started)


def run_case(
    steps: list[tuple[Observation, Action, np.ndarray]],
    recorders: dict[str, type],
    tmp: Path,
    rounds: int,
    work: np.ndarray,
    repeats: int,
    world_s: float,
) -> dict[str, dict[str, Any]]:
    """Alternate rounds without and with each recorder, so that drifting CPU speed hits them all alike."""
    cases: dict[str, type | None] = {"none": None, **recorders}
    samples: dict[str, dict[str, list[float]]] = {
        name: {k: [] for k in ("plan", "log_step", "close", "round")} for name in cases
    }
    sizes: dict[str, list[int]] = {name: [] for name in recorders}
    for round_index in range(rounds):
        for name, recorder_class in cases.items():
            path = tmp / f"{name}-round{round_index}.rrd"
            run_round(steps, recorder_class, path, work, repeats, world_s, samples[name])
            if recorder_class is not None:
                sizes[name].append(path.stat().st_size)
    figures: dict[str, dict[str, Any]] = {}
    for name, got in samples.items():
        figures[name] = {
            "plan_us": percentiles_us(got["plan"]),
            "log_step_us": percentiles_us(got["log_step"]),
            "close_ms": 1000 * float(np.mean(got["close"])),
            "round_s": float(np.mean(got["round"])),
        }
        if name in sizes:
            figures[name]["bytes_per_step"] = float(np.mean(sizes[name])) / len(steps)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300, help="steps per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds without / with a recorder, alternated")
    parser.add_argument("--plan-ms", type=float, default=10.0, help="stand-in planning time per step")
    parser.add_argument("--world-ms", type=float, default=2.0, help="idle time per step (the world's physics)")
    parser.add_argument("--baseline", type=Path, help="another recorder module to time beside this one")
    parser.add_argument("--baseline-queue", type=Path, help="a BackgroundRecorder module to wrap the baseline in")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    recorders: dict[str, type] = {"recorder": SessionRecorder}
    if args.baseline is not None:
        baseline = load_module(args.baseline, "bench_baseline_recording").SessionRecorder
        if args.baseline_queue is not None:
            baseline = queued_baseline(baseline, load_module(args.baseline_queue, "bench_baseline_queue"))
        recorders["baseline"] = baseline

    work = np.random.default_rng(0).random(100_000)
    repeats = calibrate_repeats(work, args.plan_ms)
    figures: dict[str, object] = {
        "steps": args.steps,
        "rounds": args.rounds,
        "plan_ms_target": args.plan_ms,
        "world_ms": args.world_ms,
    }
    with tempfile.TemporaryDirectory() as tmp:
        for camera in (False, True):
            steps = [synthetic_step(i, camera) for i in range(args.steps)]
            name = "with_camera" if camera else "no_camera"
            figures[name] = result = run_case(
                steps, recorders, Path(tmp), args.rounds, work, repeats, args.world_ms / 1000
            )
            none = result["none"]
            for recorder_name, got in result.items():
                plan, log = got["plan_us"], got["log_step_us"]
                size = f"{got['bytes_per_step'] / 1024:5.1f} KiB/step" if "bytes_per_step" in got else ""
                print(
                    f"{name:<11} {recorder_name:<9} plan p50/p95 {plan['p50']:6.0f}/{plan['p95']:6.0f} us | "
                    f"log_step mean {log['mean']:5.0f} p99 {log['p99']:5.0f} us | close {got['close_ms']:6.1f} ms | "
                    f"round {got['round_s']:6.2f} s ({got['round_s'] / none['round_s']:.2f}x) {size}"
                )
    if args.json:
        atomic_write(args.json, json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
