"""How close our rasters are to l5kit's own, frame by frame, on the same data.

The reference comes from bench/l5kit_reference.py, run in a scratch environment with l5kit 1.5.0 (see
its docstring); this script runs in the project's environment and never imports l5kit.

    python bench/bench_raster_l5kit.py DATA ref.npz [--json PATH]

A reference with history (``--history-frames K``) is compared channel by channel with ours drawn at
``history_num_frames=K``: the agents and the ego of every frame, then the map.

DATA is the zarr the reference was made from (box_debug: two channels compared, agents and ego), or
the dataset directory (py_semantic: five channels; our map is read from its semantic_map.pb with the
world transform of its meta.json). Ours are drawn with ``style="l5kit"``. Per channel: IoU of the
pixels above 0.5, the largest and the mean
absolute difference in 0..255 units, and the share of pixels that differ at all. A reference made with
``--ego-dataset`` (l5kit's EgoDataset) also has the ego's future targets: their largest differences from
our samples' (``model.data.samples``) are reported too.
"""

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from model.data.dataset_dir import open_dataset
from model.data.samples import EgoSamples
from model.raster import L5KIT_CONFIG


def channel_agreement(ours: np.ndarray, theirs: np.ndarray) -> dict[str, float]:
    """Agreement of two (N, H, W) uint8 stacks of one channel."""
    mine, ref = ours > 127, theirs > 127
    union = np.logical_or(mine, ref).sum()
    difference = np.abs(ours.astype(np.int16) - theirs.astype(np.int16))
    return {
        "iou_above_half": float(np.logical_and(mine, ref).sum() / union) if union else 1.0,
        "max_abs_diff_255": int(difference.max()),
        "mean_abs_diff_255": float(difference.mean()),
        "share_of_pixels_differing": float((difference > 0).mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="the zarr or dataset directory the reference was made from")
    parser.add_argument("reference", type=Path, help="output of bench/l5kit_reference.py")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    reference = np.load(args.reference)
    theirs = reference["image"]
    history = int(reference["history_num_frames"]) if "history_num_frames" in reference else 0
    config = dataclasses.replace(L5KIT_CONFIG, history_num_frames=history)
    samples = EgoSamples(open_dataset(args.data, own_maps=False), config)  # the map l5kit read, not ours
    ours = [samples[int(i)] for i in reference["frame_index"]]
    # box_debug has the box channels only, which come first in both layouts
    images = np.stack([np.round(o["image"][..., : theirs.shape[-1]] * 255).astype(np.uint8) for o in ours])
    names = config.channel_names[: theirs.shape[-1]]
    result = {
        "data": str(args.data),
        "map_type": str(reference["map_type"]),
        "history_num_frames": history,
        "rasters": int(len(images)),
        "channels": {name: channel_agreement(images[..., c], theirs[..., c]) for c, name in enumerate(names)},
    }
    if "target_positions" in reference:
        result["targets_max_abs_diff"] = {
            key: float(np.abs(np.stack([o[key] for o in ours]) - reference[key]).max())
            for key in ("target_positions", "target_yaws", "target_availabilities")
        }
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
