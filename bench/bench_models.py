"""CPU latency of BCSSN and the baselines, in one run, under successively optimised inference setups.

Setups (each applies to every network, so ratios compare like with like):
  eager          eval() + torch.no_grad(), the network as trained (RepVGG multi-branch, BN separate)
  fused          + inference form (BN folded into convs, RepVGG re-parameterised) + inference_mode
  channels_last  + channels-last weights and input (oneDNN's preferred conv layout)
  onnxruntime    the fused network exported to ONNX, ONNX Runtime CPU, all graph optimisations
  compiled       (--compile) channels_last + torch.compile (inductor; compiles during warmup)

Latency = median of --repeats timed forward passes after --warmup untimed ones, per batch size,
taken round-robin over all networks and setups (see ``measure``).
Prints a table and writes JSON (--json). Weights are random: latency does not depend on them.

    python bench/bench_models.py --json bench_models.json
"""

import argparse
import copy
import json
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from model.networks import count_flops, count_parameters, create_network, list_networks, prepare_for_inference
from model.networks.onnx_export import INPUT_NAME, OUTPUT_NAME, export_onnx

BASE_SETUPS = ("eager", "fused", "channels_last", "onnxruntime")
REFERENCE = "resnet50"
Forward = Callable[[np.ndarray], Any]  # (B, 5, 224, 224) float32 batch -> trajectories


def torch_forward(model: nn.Module, grad_mode: Callable[[], Any], channels_last: bool) -> Forward:
    """numpy NCHW batch -> output; the numpy -> tensor conversion is part of the timed call."""
    memory_format = torch.channels_last if channels_last else torch.contiguous_format

    def forward(batch: np.ndarray) -> torch.Tensor:
        with grad_mode():
            return model(torch.from_numpy(batch).contiguous(memory_format=memory_format))

    return forward


def onnx_forward(model: nn.Module, directory: Path, name: str, threads: int) -> Forward:
    import onnxruntime

    path = export_onnx(model, directory / f"{name}.onnx", {"network": name})
    options = onnxruntime.SessionOptions()
    options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.intra_op_num_threads = threads
    session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return lambda batch: session.run([OUTPUT_NAME], {INPUT_NAME: batch})


def setup_forwards(name: str, directory: Path, threads: int, compile_too: bool) -> dict[str, Forward]:
    """One forward per setup, each on its own copy of one seeded network (the conversions are in place)."""
    torch.manual_seed(0)
    model = create_network(name).eval()
    fused = prepare_for_inference(copy.deepcopy(model))
    channels_last = copy.deepcopy(fused).to(memory_format=torch.channels_last)
    forwards = {
        "eager": torch_forward(model, torch.no_grad, channels_last=False),
        "fused": torch_forward(fused, torch.inference_mode, channels_last=False),
        "channels_last": torch_forward(channels_last, torch.inference_mode, channels_last=True),
        "onnxruntime": onnx_forward(copy.deepcopy(fused), directory, name, threads),
    }
    if compile_too:
        compiled = torch.compile(copy.deepcopy(channels_last), dynamic=False)
        forwards["compiled"] = torch_forward(compiled, torch.inference_mode, channels_last=True)
    return forwards


def measure(
    names: list[str], batch_sizes: list[int], warmup: int, repeats: int, threads: int, compile_too: bool
) -> list[dict[str, Any]]:
    """Median latency of every (network, setup, batch), timed round-robin: repeat r times each of
    them once before repeat r + 1 starts, so a load change on a shared machine hits all alike."""
    rng = np.random.default_rng(0)
    batches = {b: rng.random((b, 5, 224, 224), dtype=np.float32) for b in batch_sizes}
    with tempfile.TemporaryDirectory() as directory:
        forwards = {
            (name, setup): forward
            for name in names
            for setup, forward in setup_forwards(name, Path(directory), threads, compile_too).items()
        }
        samples: dict[tuple[str, str, int], list[float]] = {}
        for repeat in range(warmup + repeats):
            for b, batch in batches.items():
                for (name, setup), forward in forwards.items():
                    start = time.perf_counter()
                    forward(batch)
                    if repeat >= warmup:
                        samples.setdefault((name, setup, b), []).append(time.perf_counter() - start)
            print(f"  repeat {repeat + 1}/{warmup + repeats}", flush=True)
    rows = []
    for name in names:
        network = create_network(name)
        info = {"network": name, "params": count_parameters(network), "gflops": count_flops(network) / 1e9}
        for setup in BASE_SETUPS + (("compiled",) if compile_too else ()):
            latency = {f"b{b}_ms": 1000.0 * statistics.median(samples[name, setup, b]) for b in batch_sizes}
            rows.append(info | {"setup": setup} | latency)
    return rows


def add_ratios(rows: list[dict[str, Any]], batch_sizes: list[int]) -> None:
    """speedup_vs_resnet50_*: ResNet-50 latency / this latency, same setup and batch (>1 = faster)."""
    reference = {row["setup"]: row for row in rows if row["network"] == REFERENCE}
    for row in rows:
        for b in batch_sizes:
            if row["setup"] in reference:
                row[f"speedup_vs_resnet50_b{b}"] = reference[row["setup"]][f"b{b}_ms"] / row[f"b{b}_ms"]


def print_table(rows: list[dict[str, Any]], batch_sizes: list[int]) -> None:
    head = ["network", "params", "GFLOPs", "setup"]
    head += [f"b{b} ms" for b in batch_sizes] + [f"R50/this b{b}" for b in batch_sizes]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        cells = [row["network"], f"{row['params'] / 1e6:.2f} M", f"{row['gflops']:.2f}", row["setup"]]
        cells += [f"{row[f'b{b}_ms']:.1f}" for b in batch_sizes]
        cells += [f"{row.get(f'speedup_vs_resnet50_b{b}', float('nan')):.2f}" for b in batch_sizes]
        print("| " + " | ".join(cells) + " |")


def best_bcssn_summary(rows: list[dict[str, Any]], batch_sizes: list[int]) -> dict[str, Any]:
    """BCSSN's fastest setup per batch vs ResNet-50 eager and vs ResNet-50's own fastest setup."""
    summary = {}
    for b in batch_sizes:
        key = f"b{b}_ms"
        bcssn = min((r for r in rows if r["network"] == "bcssn"), key=lambda r: r[key])
        resnet = [r for r in rows if r["network"] == REFERENCE]
        resnet_best = min(resnet, key=lambda r: r[key])
        resnet_eager = next(r for r in resnet if r["setup"] == "eager")
        summary[f"b{b}"] = {
            "bcssn_best_setup": bcssn["setup"],
            "bcssn_ms": bcssn[key],
            "resnet50_eager_ms": resnet_eager[key],
            "resnet50_best_setup": resnet_best["setup"],
            "resnet50_best_ms": resnet_best[key],
            "speedup_vs_resnet50_eager": resnet_eager[key] / bcssn[key],
            "speedup_vs_resnet50_best": resnet_best[key] / bcssn[key],
        }
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--networks", default=",".join(list_networks(raster_only=True)))
    parser.add_argument("--batch-sizes", default="1,16")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(), help="intra-op threads (torch and ORT)")
    parser.add_argument("--compile", action="store_true", help="add the torch.compile setup (minutes of compiling)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    names = args.networks.split(",")
    if REFERENCE not in names:
        parser.error(f"--networks must include {REFERENCE}: the ratios are relative to it")
    batch_sizes = [int(b) for b in args.batch_sizes.split(",")]
    print(f"CPU latency, {args.threads} threads, median of {args.repeats} after {args.warmup} warmup", flush=True)
    if args.warmup < 1:
        parser.error("--warmup must be >= 1 (compiling and ORT's first run happen there)")
    rows = measure(names, batch_sizes, args.warmup, args.repeats, args.threads, args.compile)
    add_ratios(rows, batch_sizes)
    print_table(rows, batch_sizes)
    summary = best_bcssn_summary(rows, batch_sizes) if "bcssn" in names else {}
    for batch, figures in summary.items():
        print(
            f"{batch}: BCSSN ({figures['bcssn_best_setup']}) {figures['bcssn_ms']:.1f} ms = "
            f"{figures['speedup_vs_resnet50_eager']:.2f}x faster than ResNet-50 eager, "
            f"{figures['speedup_vs_resnet50_best']:.2f}x than ResNet-50 {figures['resnet50_best_setup']}"
        )
    if args.json is not None:
        document = {
            "machine": {
                "processor": platform.processor() or platform.machine(),
                "threads": args.threads,
                "torch": torch.__version__,
            },
            "warmup": args.warmup,
            "repeats": args.repeats,
            "compile": args.compile,
            "rows": rows,
            "bcssn_vs_resnet50": summary,
        }
        args.json.write_text(json.dumps(document, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
