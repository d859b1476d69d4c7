"""Make an l5kit dataset directory from the real one-scene sample plus a made-up semantic map, so the map
channels (traffic-light colours included) can be compared with l5kit on real frames.

The sample comes without its map. This one is laid along the logged ego path: three lanes side by side
cut into 25 m pieces, a crosswalk across them every 60 m, and every lane controlled by one of the
traffic-light faces the sample logs (their on / off states are real; the colour of each face is made
up, cycling red, yellow, green). The zarr is copied as it is.

    python bench/l5kit_sample_map.py OUT_DIR [--zarr ../shared/data/l5kit_sample/single_scene.zarr]
"""

import argparse
import shutil
from pathlib import Path

import numpy as np

from model.data.dataset_dir import META_FILE, MOCK_WORLD_TO_ECEF, SEMANTIC_MAP_FILE, ZARR_NAME
from model.data.l5kit_zarr import L5kitZarr
from model.data.semantic_map import fragment_from_road_map
from model.files import atomic_write
from model.scene import RoadMap

LANE_WIDTH_M = 3.5
LANE_OFFSETS_M = (-LANE_WIDTH_M, 0.0, LANE_WIDTH_M)
PIECE_M = 25.0
CROSSWALK_EVERY_M = 60.0
COLOURS = ("red", "yellow", "green")
DEFAULT_ZARR = Path(__file__).resolve().parents[1].parent / "shared/data/l5kit_sample/single_scene.zarr"


def offset_polyline(points: np.ndarray, offset_m: float) -> np.ndarray:
    """``points`` (K, 2) moved ``offset_m`` to their left (per-vertex normals of the central differences)."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    return points + offset_m * np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)


def sample_map(ego_xy_m: np.ndarray, face_ids: list[str]) -> RoadMap:
    """Lanes along the ego's logged path (``ego_xy_m``, (F, 2)), each controlled by one of ``face_ids``."""
    moving = np.r_[True, np.linalg.norm(np.diff(ego_xy_m, axis=0), axis=-1) > 0.05]
    path = ego_xy_m[moving]
    along = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=-1))]
    ids, lefts, rights, controls = [], [], [], []
    for lane, offset in enumerate(LANE_OFFSETS_M):
        for piece, start in enumerate(np.arange(0.0, along[-1] - 1.0, PIECE_M)):
            s = np.linspace(start, min(start + PIECE_M, along[-1]), 11)
            centre = np.stack([np.interp(s, along, path[:, 0]), np.interp(s, along, path[:, 1])], axis=-1)
            lefts.append(offset_polyline(centre, offset + LANE_WIDTH_M / 2))
            rights.append(offset_polyline(centre, offset - LANE_WIDTH_M / 2))
            ids.append(f"lane-{lane}-{piece}")
            controls.append((face_ids[len(ids) % len(face_ids)],))
    crosswalks = []
    for s in np.arange(CROSSWALK_EVERY_M / 2, along[-1], CROSSWALK_EVERY_M):
        centre = np.stack([np.interp([s - 2.0, s + 2.0], along, path[:, d]) for d in range(2)], axis=-1)
        half = 1.5 * LANE_WIDTH_M + 1.0
        crosswalks.append(np.concatenate([offset_polyline(centre, half), offset_polyline(centre, -half)[::-1]]))
    return RoadMap(
        lane_ids=tuple(ids),
        centerlines=tuple((a + b) / 2 for a, b in zip(lefts, rights, strict=True)),
        left_boundaries=tuple(lefts),
        right_boundaries=tuple(rights),
        lane_traffic_controls=tuple(controls),
        crosswalks=tuple(crosswalks),
        face_colors=tuple((face, COLOURS[i % 3]) for i, face in enumerate(face_ids)),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--zarr", type=Path, default=DEFAULT_ZARR)
    args = parser.parse_args()
    if args.out.exists():
        raise SystemExit(f"{args.out} exists")
    data = L5kitZarr(args.zarr)
    face_ids = sorted(set(data.traffic_light_faces["face_id"].tolist()))
    road_map = sample_map(data.ego_xy_m, face_ids)
    shutil.copytree(args.zarr, args.out / ZARR_NAME)
    atomic_write(args.out / META_FILE, f'{{"world_to_ecef": {MOCK_WORLD_TO_ECEF.tolist()}}}\n'.encode())
    atomic_write(args.out / SEMANTIC_MAP_FILE, fragment_from_road_map(road_map, MOCK_WORLD_TO_ECEF).SerializeToString())
    print(
        f"{args.out}: {len(road_map.lane_ids)} lanes, {len(road_map.crosswalks)} crosswalks, "
        f"{len(face_ids)} traffic-light faces"
    )


if __name__ == "__main__":
    main()
