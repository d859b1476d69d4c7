"""NetworkPlanner: a checkpoint as a Planner, one forward pass per batch."""

from pathlib import Path

import numpy as np
import pytest
import torch

from model.networks import create_network
from model.networks.checkpoint import load_checkpoint, save_checkpoint
from model.networks.onnx_export import onnx_cache_path
from model.planners.base import Planner, PlanningInput
from model.planners.learned import NetworkPlanner, default_checkpoint_path
from model.planners.runtime import PlannerRuntime
from model.scene import EMPTY_MAP, SceneFrame


def scene() -> SceneFrame:
    return SceneFrame(
        ego_xy_m=np.zeros(2), ego_yaw_rad=0.0, ego_extent_m=np.array([4.5, 1.9]), ego_velocity_mps=np.array([5.0, 0.0])
    )


@pytest.fixture(scope="module")
def runtime(tmp_path_factory: pytest.TempPathFactory) -> PlannerRuntime:
    """One ONNX export cache for the module (an export takes up to a minute on a loaded 2-core machine)."""
    return PlannerRuntime(cache_dir=tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = create_network("bcssn")
    for branch in model.bifr.branches:
        torch.nn.init.normal_(branch.fc2.weight, std=0.05)
    path = tmp_path_factory.mktemp("ckpt") / "bcssn.safetensors"
    save_checkpoint(path, model, "bcssn", {})
    return path


@pytest.mark.parametrize("backend", ["torch", "onnxruntime"])
@pytest.mark.slow
def test_plans_a_batch_like_the_network(checkpoint: Path, runtime: PlannerRuntime, backend: str) -> None:
    planner = NetworkPlanner(checkpoint, backend=backend, runtime=runtime)
    assert isinstance(planner, Planner) and planner.name == "bcssn" and planner.needs_raster
    rasters = np.random.default_rng(0).random((2, 224, 224, 5), dtype=np.float32)
    plans = planner.plan([PlanningInput(scene(), EMPTY_MAP, raster) for raster in rasters])
    assert plans.shape == (2, 12, 3) and plans.dtype == np.float64

    reference, _ = load_checkpoint(checkpoint)
    with torch.no_grad():
        expected = reference(torch.from_numpy(rasters).permute(0, 3, 1, 2).contiguous()).numpy()
    np.testing.assert_allclose(plans, expected, atol=1e-4)
    assert planner.plan([]).shape == (0, 12, 3)


def test_onnxruntime_is_the_cpu_default_and_its_export_is_cached(checkpoint: Path, runtime: PlannerRuntime) -> None:
    cached = onnx_cache_path(checkpoint, runtime.cache_dir)
    first = NetworkPlanner(checkpoint, runtime=runtime)
    assert first.backend == "onnxruntime" and cached.is_file()
    stamp = cached.stat().st_mtime_ns
    rasters = np.random.default_rng(1).random((3, 224, 224, 5), dtype=np.float32)
    batch = [PlanningInput(scene(), EMPTY_MAP, raster) for raster in rasters]
    again = NetworkPlanner(checkpoint, runtime=runtime)
    assert cached.stat().st_mtime_ns == stamp  # read, not exported again
    np.testing.assert_allclose(again.plan(batch), NetworkPlanner(checkpoint, backend="torch").plan(batch), atol=1e-4)
    assert NetworkPlanner(checkpoint, backend="torch").backend == "torch"


def test_the_planner_device_comes_from_the_runtime_and_one_torch_lacks_is_refused_with_the_reason(
    checkpoint: Path, runtime: PlannerRuntime
) -> None:
    assert NetworkPlanner(checkpoint, runtime=runtime.model_copy(update={"device": "cpu"})).backend == "onnxruntime"
    no_gpu = PlannerRuntime(device="cuda:99", cache_dir=runtime.cache_dir)  # no machine has a hundredth GPU
    with pytest.raises(ValueError, match=r"planner device 'cuda:99': torch .* sees \d+ CUDA device"):
        NetworkPlanner(checkpoint, runtime=no_gpu)
    with pytest.raises(ValueError, match="'gpu' is not a planner device"):
        PlannerRuntime(device="gpu")


def test_rejects_missing_or_misshapen_rasters(checkpoint: Path, runtime: PlannerRuntime) -> None:
    planner = NetworkPlanner(checkpoint, runtime=runtime)
    with pytest.raises(ValueError, match="needs a raster"):
        planner.plan([PlanningInput(scene(), EMPTY_MAP)])
    with pytest.raises(ValueError, match="shape"):
        planner.plan([PlanningInput(scene(), EMPTY_MAP, np.zeros((224, 224, 3), np.float32))])


def test_missing_checkpoint_names_the_train_command(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="bcssn-sim train"):
        NetworkPlanner(tmp_path / "absent.safetensors")
    assert default_checkpoint_path().name == "bcssn_default.safetensors"
    assert default_checkpoint_path().parent.name == "weights"


def test_the_contracts_raster_shape_is_what_the_rasterizer_renders_and_the_planner_accepts(
    checkpoint: Path, runtime: PlannerRuntime
) -> None:
    """One RASTER_SHAPE (the contract's): the raster a world may send, the one the server renders, the one a
    network planner checks."""
    from model.raster import rasterize
    from unity_protocol.messages import RASTER_SHAPE

    raster = rasterize(scene(), EMPTY_MAP)
    assert raster.shape == RASTER_SHAPE
    assert NetworkPlanner(checkpoint, runtime=runtime).plan([PlanningInput(scene(), EMPTY_MAP, raster)]).shape == (
        1,
        12,
        3,
    )


def test_planning_input_renders_the_raster_only_for_a_planner_that_needs_one(
    checkpoint: Path, runtime: PlannerRuntime
) -> None:
    from model.planners.base import planning_input
    from model.planners.expert import ExpertPlanner
    from model.raster import rasterize

    network = planning_input(NetworkPlanner(checkpoint, runtime=runtime), scene(), EMPTY_MAP)
    assert np.array_equal(network.raster, rasterize(scene(), EMPTY_MAP))
    assert planning_input(ExpertPlanner(), scene(), EMPTY_MAP).raster is None
    sent = np.zeros((224, 224, 5), dtype=np.float32)
    assert (
        planning_input(NetworkPlanner(checkpoint, runtime=runtime), scene(), EMPTY_MAP, sent).raster is sent
    )  # the world's own


def test_a_network_drives_the_in_process_loop(checkpoint: Path, runtime: PlannerRuntime) -> None:
    from bridge.convert import road_map_from_message
    from world.loop import LOCAL_WORLD_ID, plan_action
    from world.sim import MockWorld

    world = MockWorld()
    world.reset("plain", 0, 0)
    road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))
    action = plan_action(NetworkPlanner(checkpoint, runtime=runtime), world.observation(LOCAL_WORLD_ID), road_map)
    assert len(action.trajectory_ego) == 12 and len(action.trajectory_world) == 12
