"""A raster network's time per sample on ONNX Runtime (the CPU default) when a batch of B rasters runs whole
against in forward calls of K: the figures behind model.planners.runtime.DEFAULT_MICRO_BATCH. Every chunk size
of one batch size is timed in turn, round-robin, so all of them see the same machine load; the rasters are
random (the time of a dense network does not depend on its input).

    python bench/bench_micro_batch.py --threads 1 --batch-sizes 16,64 --chunks 1,2,4,8 --json out/micro.json
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from model.files import atomic_write
from model.networks import load_checkpoint, prepare_for_inference
from model.networks.onnx_export import cached_onnx_export
from model.planners.learned import default_checkpoint_path
from model.planners.onnx import Forward, onnx_forward
from model.planners.runtime import DEFAULT_RUNTIME
from unity_protocol.messages import RASTER_SHAPE


def ms_per_sample(forward: Forward, rasters: np.ndarray) -> float:
    started = time.perf_counter()
    forward(rasters)
    return (time.perf_counter() - started) * 1e3 / len(rasters)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=default_checkpoint_path())
    parser.add_argument("--threads", type=int, default=1, help="ONNX Runtime intra-op threads")
    parser.add_argument("--batch-sizes", default="16,64")
    parser.add_argument("--chunks", default="1,2,4,8", help="forward-call sizes K; the whole batch is always timed")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    model, info = load_checkpoint(args.checkpoint, "cpu")
    path = cached_onnx_export(prepare_for_inference(model), info, args.checkpoint, DEFAULT_RUNTIME.cache_dir)
    rng = np.random.default_rng(0)
    rows = []
    for batch in (int(b) for b in args.batch_sizes.split(",")):
        sizes = sorted({*(int(c) for c in args.chunks.split(",") if int(c) < batch), batch})
        forwards = {k: onnx_forward(path, threads=args.threads, micro_batch=k) for k in sizes}
        rasters = rng.random((batch, *RASTER_SHAPE), dtype=np.float32)
        for forward in forwards.values():
            forward(rasters)  # warm-up: ORT allocates its arenas on the first run of a shape
        times: dict[int, list[float]] = {k: [] for k in sizes}
        for _ in tqdm(range(args.repeats), desc=f"batch {batch}", unit="round"):
            for k, forward in forwards.items():
                times[k].append(ms_per_sample(forward, rasters))
        whole = float(np.median(times[batch]))
        for k in sizes:
            ms = float(np.median(times[k]))
            rows.append({"batch": batch, "chunk": k, "ms_per_sample": ms, "whole_over_this": whole / ms})
            print(
                f"{info.network} batch {batch:3d} in calls of {k:3d}: {ms:6.1f} ms per sample "
                f"(whole batch / this = {whole / ms:.2f}x; median of {args.repeats}, {args.threads} thread(s))"
            )
    if args.json:
        record = {"network": info.network, "threads": args.threads, "repeats": args.repeats, "rows": rows}
        atomic_write(args.json, (json.dumps(record, indent=2) + "\n").encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
