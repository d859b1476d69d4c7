"""``bcssn-sim export``: a checkpoint to ONNX, checked against onnxruntime (``model.networks.onnx_export``); the
file's metadata describes its input (raster geometry and style) as the checkpoint does."""

import argparse
from pathlib import Path

HELP = "export a checkpoint to ONNX"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--checkpoint", type=Path, default=None, help="a .safetensors checkpoint (default: the shipped BCSSN)"
    )
    parser.add_argument("--onnx", type=Path, required=True, help="output .onnx path")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from model.networks import load_checkpoint
    from model.networks.onnx_export import checkpoint_metadata, export_onnx, onnx_max_abs_error
    from model.planners.learned import TRAIN_COMMAND, default_checkpoint_path

    checkpoint = args.checkpoint or default_checkpoint_path()
    if not checkpoint.is_file():
        print(f"bcssn-sim export: no checkpoint at {checkpoint}; train one with `{TRAIN_COMMAND}`")
        return 2
    model, info = load_checkpoint(checkpoint)
    export_onnx(model, args.onnx, {**checkpoint_metadata(info), "checkpoint": str(checkpoint)})
    error = onnx_max_abs_error(model, args.onnx)
    print(f"{info.network}: wrote {args.onnx}; max |onnxruntime - torch| = {error:.2e}")
    return 0
