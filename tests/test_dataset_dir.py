"""l5kit dataset directories (zarr + semantic_map.pb + meta.json): written from mock-world episodes, read
back through the semantic map, and bad ones refused with clear errors."""

import json
import shutil

import numpy as np
import pytest
from local_server import world_against

from model.data.dataset_dir import (
    META_FILE,
    MOCK_WORLD_TO_ECEF,
    SEMANTIC_MAP_FILE,
    ZARR_NAME,
    DatasetWriter,
    open_dataset,
    read_world_to_ecef,
)
from model.data.l5kit_zarr import DatasetError
from model.data.samples import EgoSamples
from model.data.semantic_map import SemanticMapError, world_to_ecef_at
from model.data.writer import ZarrEpisodeWriter
from model.planners.expert import ExpertPlanner
from model.raster import L5KIT_CONFIG, rasterize
from model.scene import RoadMap
from world.loop import run_local_episode
from world.recording import EpisodeRecorder
from world.sim import MockWorld


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two mock-world episodes (two routes through the one town) recorded as a dataset directory."""
    directory = tmp_path_factory.mktemp("data") / "mock"
    world, planner = MockWorld(), ExpertPlanner()
    with DatasetWriter(directory) as writer:
        recorder = EpisodeRecorder(writer)
        for episode, (scenario, seed) in enumerate([("plain", 0), ("crossing", 1)]):
            run_local_episode(world, planner, scenario, seed, episode, hooks=recorder)
    return directory, world


def test_the_directory_has_l5kit_layout(recorded):
    directory, _ = recorded
    assert (directory / ZARR_NAME / "frames" / ".zarray").is_file()
    assert (directory / SEMANTIC_MAP_FILE).is_file()
    assert np.allclose(read_world_to_ecef(directory / META_FILE), MOCK_WORLD_TO_ECEF)
    assert not list(directory.rglob("*.tmp")), "no temporary file is left behind"


def test_the_semantic_map_is_the_union_of_the_scenes_maps(recorded):
    directory, world = recorded
    data = open_dataset(directory, own_maps=False)
    town = world.road_map
    semantic = data.road_map(0)
    assert data.road_map(data.num_scenes - 1) is semantic, "l5kit: one map for every scene"
    assert semantic.lane_ids == town.lane_ids and len(semantic.crosswalks) == len(town.crosswalks)
    error = max(np.abs(a - b).max() for a, b in zip(semantic.left_boundaries, town.left_boundaries, strict=True))
    assert error <= 0.005 * np.sqrt(3), "centimetre deltas"
    assert semantic.route == (), "routes are ours, not l5kit's"
    # Our own maps are still read first: the route of each episode is kept.
    assert open_dataset(directory).road_map(0).route != ()


def test_rasters_from_the_semantic_map_equal_those_from_our_own_within_rounding(recorded):
    directory, _ = recorded
    own, semantic = open_dataset(directory), open_dataset(directory, own_maps=False)
    for frame in (0, 40, 120):
        scene = int(own.frame_scene[frame])
        a = rasterize(own.scene_frame(frame), own.road_map(scene), L5KIT_CONFIG)
        b = rasterize(semantic.scene_frame(frame), semantic.road_map(scene), L5KIT_CONFIG)
        assert np.array_equal(a[..., :2], b[..., :2])
        assert np.mean(np.abs(a - b) > 0.5) < 1e-3, "a half-centimetre shift moves only a few edge pixels"


def test_training_samples_read_a_directory(recorded):
    directory, _ = recorded
    sample = EgoSamples(open_dataset(directory))[10]
    assert sample["image"].shape == (224, 224, 5) and sample["image"][..., 2:].max() > 0


def test_the_writer_refuses_a_non_empty_directory_and_lanes_that_change(tmp_path, recorded):
    directory, world = recorded
    with pytest.raises(FileExistsError):
        DatasetWriter(directory)
    frames = [world.scene()]
    town = world.road_map
    moved = RoadMap(
        lane_ids=town.lane_ids,
        centerlines=town.centerlines,
        left_boundaries=tuple(b + 1.0 for b in town.left_boundaries),
        right_boundaries=town.right_boundaries,
        crosswalks=town.crosswalks,
    )
    with DatasetWriter(tmp_path / "new") as writer:
        writer.append_scene(frames, town)
        with pytest.raises(ValueError, match="differs between two scenes"):
            writer.append_scene(frames, moved)
        assert writer.num_scenes == 1


def test_bad_directories_get_clear_errors(tmp_path, recorded):
    directory, _ = recorded
    with pytest.raises(DatasetError, match="not an l5kit zarr or dataset directory"):
        open_dataset(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="exactly one zarr"):
        open_dataset(tmp_path / "empty")
    with ZarrEpisodeWriter(tmp_path / "none.zarr"):
        pass
    with pytest.raises(DatasetError, match="no \\(committed\\) scenes"):
        open_dataset(tmp_path / "none.zarr")
    broken = tmp_path / "broken"
    shutil.copytree(directory, broken)
    (broken / META_FILE).write_text(json.dumps({"world_to_ecef": [[1, 0], [0, 1]]}))
    with pytest.raises(DatasetError, match="4x4"):
        open_dataset(broken)


def test_a_semantic_map_of_another_place_is_refused(tmp_path, recorded):
    directory, _ = recorded
    # The same map, but meta.json places the world 5 km further east: the lanes no longer meet the egos.
    shifted = tmp_path / "shifted"
    shutil.copytree(directory, shifted)
    world_to_ecef = MOCK_WORLD_TO_ECEF.copy()
    world_to_ecef[:3, 3] -= 5000.0 * MOCK_WORLD_TO_ECEF[:3, 0]
    (shifted / META_FILE).write_text(json.dumps({"world_to_ecef": world_to_ecef.tolist()}))
    with pytest.raises(SemanticMapError, match="does not match this dataset"):
        open_dataset(shifted)
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(directory, elsewhere)
    (elsewhere / META_FILE).write_text(json.dumps({"world_to_ecef": world_to_ecef_at(-33.9, 151.2).tolist()}))
    with pytest.raises(SemanticMapError, match="does not match this dataset"):
        open_dataset(elsewhere)


@pytest.mark.timeout(120)
def test_world_record_dir_writes_a_dataset_directory(tmp_path):
    flags = ["--scenario", "plain", "--episodes", "1", "--no-progress", "--record", str(tmp_path / "rec")]
    assert world_against("expert", *flags) == 0
    data = open_dataset(tmp_path / "rec", own_maps=False)
    assert data.num_scenes > 1 and len(data.road_map(0).lane_ids) > 0
    assert (tmp_path / "rec" / SEMANTIC_MAP_FILE).is_file() and (tmp_path / "rec" / META_FILE).is_file()
