"""An l5kit dataset directory, as l5kit's ``LocalDataManager`` finds one, read and written:

    DIR/scenes.zarr                      the zarr (any ``*.zarr`` or ``scenes/*.zarr`` when reading)
    DIR/semantic_map/semantic_map.pb     the road network (``semantic_map``)
    DIR/meta.json                        {"world_to_ecef": 4x4}: world frame -> ECEF

``open_dataset(path)`` takes a zarr or a directory; ``DatasetWriter`` writes a directory that l5kit's
``build_rasterizer`` (``py_semantic``) and ``EgoDataset`` open as they are. l5kit holds one semantic map
per dataset, so the writer keeps the union of its scenes' maps (lanes by id, which must not change
geometry between scenes; the mock world's scenes share one town). Our own per-scene maps stay in the
zarr too (routes and speed limits are not in l5kit's lanes), and our reader prefers them.

Crash safety: meta.json is written first, the semantic map is rewritten (temp name, rename) before the
zarr commits a scene that adds to it, so every committed scene's map is on disk.
"""

import json
from pathlib import Path
from types import TracebackType

import numpy as np

from model.data.l5kit_zarr import DatasetError, L5kitZarr
from model.data.semantic_map import SemanticMapError, fragment_from_road_map, read_semantic_map, world_to_ecef_at
from model.data.writer import ZarrEpisodeWriter
from model.files import atomic_write
from model.scene import EMPTY_MAP, RoadMap, SceneFrame

META_FILE = "meta.json"
SEMANTIC_MAP_FILE = "semantic_map/semantic_map.pb"
ZARR_NAME = "scenes.zarr"
# Where the mock world's origin is put on Earth (any place works; this is near Lyft's Palo Alto data).
MOCK_WORLD_LAT_LNG_DEG = (37.4292, -122.1381)
MOCK_WORLD_TO_ECEF = world_to_ecef_at(*MOCK_WORLD_LAT_LNG_DEG)
# The dataset's first ego must be this close to some lane of its semantic map, else the map is another place's.
MAX_EGO_TO_MAP_M = 1000.0


def read_world_to_ecef(meta_path: Path) -> np.ndarray:
    """The 4x4 world -> ECEF matrix of a meta.json, checked (finite, invertible, affine)."""
    try:
        matrix = np.array(json.loads(meta_path.read_text())["world_to_ecef"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise DatasetError(f"{meta_path}: no readable 'world_to_ecef' ({error})") from error
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)) or not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise DatasetError(f"{meta_path}: world_to_ecef must be a finite 4x4 affine matrix, got shape {matrix.shape}")
    if abs(np.linalg.det(matrix[:3, :3])) < 1e-6:
        raise DatasetError(f"{meta_path}: world_to_ecef is not invertible")
    return matrix


def _find_zarr(directory: Path) -> Path:
    found = sorted(p for pattern in ("*.zarr", "scenes/*.zarr") for p in directory.glob(pattern) if p.is_dir())
    if len(found) != 1:
        listed = ", ".join(str(p.relative_to(directory)) for p in found) or "none"
        raise DatasetError(f"{directory}: a dataset directory holds exactly one zarr (found: {listed})")
    return found[0]


def _check_map_near_ego(road_map: RoadMap, data: L5kitZarr, map_path: Path) -> None:
    if not road_map.left_boundaries:
        return
    vertices = np.concatenate(road_map.left_boundaries + road_map.right_boundaries)
    distance = float(np.min(np.linalg.norm(vertices - data.ego_xy_m[0], axis=-1)))
    if distance > MAX_EGO_TO_MAP_M:
        raise SemanticMapError(
            f"{map_path}: its nearest lane is {distance / 1000:.1f} km from the dataset's first ego "
            "pose: the map does not match this dataset (or its meta.json)"
        )


def open_dataset(path: str | Path, own_maps: bool = True) -> L5kitZarr:
    """An l5kit zarr, or a dataset directory read with its semantic map: scenes without a map of ours get it,
    and with ``own_maps=False`` every scene does (what l5kit sees: our exact maps rounded to centimetres)."""
    path = Path(path)
    if (path / ".zgroup").is_file():
        return L5kitZarr(path)
    if not path.is_dir():
        raise DatasetError(f"{path}: not an l5kit zarr or dataset directory")
    zarr_path = _find_zarr(path)
    map_path = path / SEMANTIC_MAP_FILE
    if not map_path.is_file():
        return L5kitZarr(zarr_path)
    road_map = read_semantic_map(map_path, read_world_to_ecef(path / META_FILE))
    data = L5kitZarr(zarr_path, semantic_map=road_map, own_maps=own_maps)
    _check_map_near_ego(road_map, data, map_path)
    return data


def _merge_maps(union: RoadMap, road_map: RoadMap) -> RoadMap:
    """``union`` plus the lanes (by id) and crosswalks of ``road_map`` not in it yet; ValueError on a lane
    whose geometry differs (one l5kit semantic map cannot hold two versions of it)."""
    known = {lane_id: i for i, lane_id in enumerate(union.lane_ids)}
    new = []
    for i, lane_id in enumerate(road_map.lane_ids):
        if lane_id not in known:
            new.append(i)
            continue
        j = known[lane_id]
        if not (
            np.array_equal(union.left_boundaries[j], road_map.left_boundaries[i])
            and np.array_equal(union.right_boundaries[j], road_map.right_boundaries[i])
        ):
            raise ValueError(
                f"lane {lane_id!r} differs between two scenes' maps; an l5kit dataset holds one "
                "semantic map, so its scenes must share their lanes"
            )
    crosswalks = [c for c in road_map.crosswalks if not any(np.array_equal(c, u) for u in union.crosswalks)]
    if not new and not crosswalks:
        return union

    def pick(field: str, default) -> tuple:
        values = getattr(road_map, field) or (default,) * len(road_map.lane_ids)
        return tuple(getattr(union, field) or (default,) * len(union.lane_ids)) + tuple(values[i] for i in new)

    return RoadMap(
        lane_ids=pick("lane_ids", ""),
        centerlines=pick("centerlines", None),
        left_boundaries=pick("left_boundaries", None),
        right_boundaries=pick("right_boundaries", None),
        successors=pick("successors", ()),
        adjacent_lanes=pick("adjacent_lanes", ("", "")),
        lane_traffic_controls=pick("lane_traffic_controls", ()),
        face_colors=union.face_colors + tuple(f for f in road_map.face_colors if f not in union.face_colors),
        crosswalks=union.crosswalks + tuple(crosswalks),
    )


class DatasetWriter:
    """Writes scenes into a new l5kit dataset directory; the ``ZarrEpisodeWriter`` interface (append_scene,
    num_scenes, close, context manager)."""

    def __init__(
        self, directory: str | Path, world_to_ecef: np.ndarray = MOCK_WORLD_TO_ECEF, overwrite: bool = False
    ) -> None:
        self.directory = Path(directory)
        if self.directory.exists() and any(self.directory.iterdir()) and not overwrite:
            raise FileExistsError(f"{self.directory} exists and is not empty (pass overwrite=True to replace it)")
        self.world_to_ecef = np.asarray(world_to_ecef, dtype=np.float64)
        atomic_write(
            self.directory / META_FILE,
            (json.dumps({"world_to_ecef": self.world_to_ecef.tolist()}, indent=1) + "\n").encode(),
        )
        self._zarr = ZarrEpisodeWriter(self.directory / ZARR_NAME, overwrite=overwrite)
        self._map = EMPTY_MAP
        self._write_map()

    @property
    def path(self) -> Path:
        return self.directory

    @property
    def num_scenes(self) -> int:
        return self._zarr.num_scenes

    def _write_map(self) -> None:
        fragment = fragment_from_road_map(self._map, self.world_to_ecef)
        atomic_write(self.directory / SEMANTIC_MAP_FILE, fragment.SerializeToString())

    def append_scene(self, frames: list[SceneFrame], road_map: RoadMap, host: str = "mock-world") -> None:
        merged = _merge_maps(self._map, road_map)
        if merged is not self._map:
            self._map = merged
            self._write_map()
        self._zarr.append_scene(frames, road_map, host=host)

    def close(self) -> None:
        self._zarr.close()

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()
