"""The checkpoint describes its input: a network trained on one raster style is served rasters of that style."""

import argparse
import json
import shutil
from pathlib import Path
from typing import get_args

import numpy as np
import pytest

from bcssn_sim.cli.export import configure as configure_export
from bcssn_sim.cli.train import configure as configure_train
from model.data.dataset_dir import open_dataset
from model.data.vectorize import RADIUS_M
from model.data.writer import ZarrEpisodeWriter
from model.files import checkpoint_config_path
from model.networks.checkpoint import read_checkpoint_info
from model.planners.base import Planner, planner_raster_config, planning_input
from model.planners.expert import ExpertPlanner
from model.planners.learned import NetworkPlanner
from model.planners.registry import make_planner
from model.planners.runtime import PlannerRuntime
from model.raster import DEFAULT_CONFIG, L5KIT_CONFIG, RasterConfig, RasterStyleName, rasterize
from world.loop import run_local_episode
from world.recording import EpisodeRecorder
from world.sim import MockWorld

pytestmark = pytest.mark.usefixtures("one_thread")

TINY_BCSSN = [
    "--set",
    "bifr_grid=8",
    "--set",
    "stem_channels=[8,8,8]",
    "--set",
    "stage_channels=[8,16,16,16]",
    "--set",
    "stage_heads=[1,1,1,1]",
    "--set",
    "kv_reduction=[2,1,1,1]",
    "--set",
    "projection_dim=16",
]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One expert episode of the mock world, recorded as an l5kit zarr."""
    path = tmp_path_factory.mktemp("rec") / "mock.zarr"
    with ZarrEpisodeWriter(path) as writer:
        run_local_episode(MockWorld(), ExpertPlanner(), "lead_brake", 3, hooks=EpisodeRecorder(writer))
    return path


def train_tiny(recording: Path, out: Path, *extra: str) -> Path:
    parser = argparse.ArgumentParser()
    configure_train(parser)
    argv = ["--model", "bcssn", "--data", str(recording), "--val", str(recording), "--out", str(out)]
    argv += ["--epochs", "1", "--batch-size", "4", "--max-samples", "8", "--no-progress", "--device", "cpu"]
    args = parser.parse_args([*argv, *TINY_BCSSN, *extra])
    assert args.run(args) == 0
    return out / "best.safetensors"


@pytest.fixture(scope="module")
def l5kit_checkpoint(recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_tiny(recording, tmp_path_factory.mktemp("run"), "--raster-style", "l5kit")


def served_raster(planner: Planner, recording: Path) -> np.ndarray:
    """The raster ``planner`` is given for frame 20 of the recording."""
    data = open_dataset(recording)
    raster = planning_input(planner, data.scene_frame(20), data.road_map(0)).raster
    assert raster is not None
    return raster


def expected_raster(recording: Path, config: RasterConfig) -> np.ndarray:
    data = open_dataset(recording)
    return rasterize(data.scene_frame(20), data.road_map(0), config, cut_from_layer=True)


def test_a_network_trained_on_l5kit_rasters_is_served_l5kit_rasters(
    recording: Path, l5kit_checkpoint: Path, tmp_path: Path
) -> None:
    assert read_checkpoint_info(l5kit_checkpoint).metadata["training"]["raster_style"] == "l5kit"
    runtime = PlannerRuntime(cache_dir=tmp_path / "cache")
    for planner in (
        make_planner("network", l5kit_checkpoint, runtime=runtime),
        make_planner("network", l5kit_checkpoint, safety=True, runtime=runtime),
    ):
        given = served_raster(planner, recording)
        assert np.array_equal(given, expected_raster(recording, L5KIT_CONFIG))
        assert not np.array_equal(given, expected_raster(recording, DEFAULT_CONFIG))


@pytest.mark.slow
def test_its_onnx_export_is_served_l5kit_rasters_too(recording: Path, l5kit_checkpoint: Path, tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    configure_export(parser)
    args = parser.parse_args(["--checkpoint", str(l5kit_checkpoint), "--onnx", str(tmp_path / "l5kit.onnx")])
    assert args.run(args) == 0
    planner = make_planner("onnx", tmp_path / "l5kit.onnx")
    assert planner_raster_config(planner) == L5KIT_CONFIG
    assert np.array_equal(served_raster(planner, recording), expected_raster(recording, L5KIT_CONFIG))


def test_a_checkpoint_from_before_raster_styles_loads_in_the_default_style_with_a_warning(
    l5kit_checkpoint: Path, tmp_path: Path
) -> None:
    old = tmp_path / "old.safetensors"
    shutil.copy(l5kit_checkpoint, old)
    document = json.loads(checkpoint_config_path(l5kit_checkpoint).read_text())
    del document["input"]["style"]
    checkpoint_config_path(old).write_text(json.dumps(document))
    with pytest.warns(UserWarning, match=r"old\.json does not record its raster style .* default style 'bcssn'"):
        planner = NetworkPlanner(old, backend="torch")
    assert planner_raster_config(planner) == DEFAULT_CONFIG


def test_a_dataset_drawn_otherwise_than_the_run_says_is_refused(recording: Path, tmp_path: Path) -> None:
    from model.data.dataset import EgoPlanningDataset
    from model.training.config import TrainConfig
    from model.training.trainer import train

    config = TrainConfig(out_dir=tmp_path / "run", raster_style="bcssn", progress=False, device="cpu")
    l5kit = EgoPlanningDataset(recording, L5KIT_CONFIG)
    with pytest.raises(ValueError, match="the training set's rasters are drawn as .*'l5kit'.* style is 'bcssn'"):
        train(config, l5kit, l5kit)


def test_the_training_configs_styles_are_the_rasterizers() -> None:
    from model.training.config import RasterStyle

    assert set(get_args(RasterStyle)) == set(get_args(RasterStyleName))


def test_a_vectorized_checkpoint_of_other_polylines_is_refused(tmp_path: Path) -> None:
    from model.networks import create_network
    from model.networks.checkpoint import save_checkpoint

    checkpoint = tmp_path / "vectorized.safetensors"
    save_checkpoint(checkpoint, create_network("vectorized", dim=16, local_layers=1, heads=2), "vectorized", {})
    document = json.loads(checkpoint_config_path(checkpoint).read_text())
    assert document["input"]["radius_m"] == RADIUS_M
    document["input"]["radius_m"] = 2 * RADIUS_M
    checkpoint_config_path(checkpoint).write_text(json.dumps(document))
    with pytest.raises(ValueError, match=r"trained on other polylines: radius_m 100\.0 \(this code: 50\.0\)"):
        NetworkPlanner(checkpoint, backend="torch")
