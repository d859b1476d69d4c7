"""Rasters made by l5kit itself, for bench/bench_raster_l5kit.py to compare ours against.

Runs in a scratch environment with l5kit 1.5.0, never in the project's (l5kit is not a dependency):

    python -m venv /work/scratch-l5kit/venv
    /work/scratch-l5kit/venv/bin/pip install "numpy<2" "zarr<3" shapely transforms3d pymap3d protobuf \
        opencv-python-headless scipy pyyaml tqdm prettytable && pip install --no-deps l5kit==1.5.0
    PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION=python /work/scratch-l5kit/venv/bin/python \
        bench/l5kit_reference.py ZARR_OR_DATASET_DIR --out ref.npz [--frames 0:236:5] [--map-type box_debug] \
        [--history-frames K]

l5kit 1.5.0 still uses ``np.int`` / ``np.float`` / ``np.bool``; numpy>=1.24 removed them, so this script
puts the builtins back before importing l5kit. With ``--map-type box_debug`` only the zarr is read. With
``py_semantic`` the argument is a dataset directory (the zarr, ``semantic_map/semantic_map.pb`` and
``meta.json``) opened through l5kit's own ``LocalDataManager`` and ``build_rasterizer``, as a user of
l5kit would; frames are read with l5kit's ``ChunkedDataset``, and with ``--ego-dataset`` the samples
come from l5kit's ``EgoDataset`` (raster and the ego's 12 future positions, yaws and availabilities;
it needs torch, which this scratch environment may borrow from the project's venv). With
``--history-frames K`` l5kit draws K past frames too: their frames, agents and faces come from l5kit's own
``get_agent_context`` (its history slice, cut at the scene's first frame; l5kit 1.5.0 has no history step
size, so it is 1). The output holds the raster as uint8 HWC (l5kit's float values are exact multiples of
1/255), each frame's index and the history length.
"""

import argparse
from pathlib import Path
from typing import Any

import numpy as np

for _alias, _builtin in (("int", int), ("float", float), ("bool", bool)):
    if _alias not in np.__dict__:
        setattr(np, _alias, _builtin)

from l5kit.data import ChunkedDataset, LocalDataManager  # noqa: E402
from l5kit.rasterization import build_rasterizer  # noqa: E402
from l5kit.sampling.agent_sampling import get_agent_context  # noqa: E402


def l5kit_config(map_type: str, zarr_name: str, history_num_frames: int = 0) -> dict:
    """The raster geometry our rasterizer uses (224 px, 0.5 m/px, ego at (0.25, 0.5)), ``history_num_frames``."""
    return {
        "format_version": 4,
        "model_params": {
            "history_num_frames": history_num_frames,
            "future_num_frames": 12,
            "step_time": 0.1,
            "render_ego_history": True,
        },
        "raster_params": {
            "raster_size": [224, 224],
            "pixel_size": [0.5, 0.5],
            "ego_center": [0.25, 0.5],
            "map_type": map_type,
            "satellite_map_key": "",
            "semantic_map_key": "semantic_map/semantic_map.pb",
            "dataset_meta_key": "meta.json",
            "filter_agents_threshold": 0.5,
            "disable_traffic_light_faces": False,
            "set_origin_to_bottom": True,
        },
        "val_data_loader": {"key": zarr_name, "batch_size": 1, "shuffle": False, "num_workers": 0},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", type=Path, help="a zarr (box_debug) or a dataset directory (py_semantic)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--frames", default="0:236:5", help="start:stop:step over the zarr's frames")
    parser.add_argument("--map-type", default="box_debug", choices=("box_debug", "py_semantic"))
    parser.add_argument("--zarr-name", default="scenes.zarr", help="the zarr inside a dataset directory")
    parser.add_argument("--ego-dataset", action="store_true", help="samples from l5kit's EgoDataset (needs torch)")
    parser.add_argument("--history-frames", type=int, default=0, metavar="K", help="past frames l5kit draws")
    args = parser.parse_args()

    if args.map_type == "box_debug":
        data_root, zarr_path = args.path.parent, args.path
    else:
        data_root, zarr_path = args.path, args.path / args.zarr_name
    cfg = l5kit_config(args.map_type, zarr_path.name, args.history_frames)
    rasterizer = build_rasterizer(cfg, LocalDataManager(str(data_root)))
    dataset = ChunkedDataset(str(zarr_path)).open()
    indices = list(range(*(int(part) for part in args.frames.split(":"))))
    indices = [i for i in indices if i < len(dataset.frames)]
    arrays: dict[str, list] = {"image": []}
    if args.ego_dataset:
        from l5kit.dataset import EgoDataset

        ego_dataset = EgoDataset(cfg, dataset, rasterizer)
        for i in indices:
            sample = ego_dataset[i]
            arrays["image"].append(np.round(sample["image"].transpose(1, 2, 0) * 255).astype(np.uint8))
            for key in ("target_positions", "target_yaws", "target_availabilities"):
                arrays.setdefault(key, []).append(sample[key])
    scene_of_frame = np.repeat(
        np.arange(len(dataset.scenes)), np.diff(dataset.scenes["frame_index_interval"], axis=1)[:, 0]
    )
    for i in [] if args.ego_dataset else indices:
        start, end = dataset.scenes[scene_of_frame[i]]["frame_index_interval"]
        # l5kit's own history sampling over the scene's frames, as its EgoDataset does it
        frames, _, agents, _, faces, _ = get_agent_context(
            i - start, dataset.frames[start:end], dataset.agents, dataset.tl_faces, args.history_frames, 0
        )
        image = rasterizer.rasterize(frames, agents, faces)
        arrays["image"].append(np.round(image * 255).astype(np.uint8))
    contents: dict[str, Any] = {key: np.stack(values) for key, values in arrays.items()}
    np.savez_compressed(
        args.out,
        frame_index=np.array(indices),
        history_num_frames=args.history_frames,
        map_type=args.map_type,
        **contents,
    )
    print(f"{len(indices)} l5kit {args.map_type} samples of {zarr_path} -> {args.out}")


if __name__ == "__main__":
    main()
