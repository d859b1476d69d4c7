"""The training loop on a synthetic dataset: loss, schedule, checkpoints, resume, budgets, DDP (gloo)."""

import json
import os
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp
from torch.utils.data import Dataset

from bridge.endpoints import free_port
from model.files import atomic_write
from model.networks import create_model, create_network
from model.networks.checkpoint import load_checkpoint, read_checkpoint_info, save_checkpoint
from model.training.checkpoint import load_state
from model.training.config import TrainConfig
from model.training.loss import availability_weighted_mse
from model.training.schedule import cosine_factor
from model.training.trainer import LOG_NAME, STATE_NAME, seeded_subset, train

TIMES_S = torch.arange(1, 13, dtype=torch.float32) * 0.1

SMALL_BCSSN = dict(
    bifr_grid=8,
    stem_channels=(8, 8, 8),
    stage_channels=(8, 16, 16, 16),
    stage_heads=(1, 1, 1, 1),
    kv_reduction=(2, 1, 1, 1),
    projection_dim=16,
)
# No BatchNorm: per-rank BN statistics would make DDP differ from one big batch by design.
SMALL_VIT = dict(image_size=32, patch_size=8, dim=16, depth=1, heads=2)


pytestmark = pytest.mark.usefixtures("one_thread")


class SyntheticPlanningDataset(Dataset):
    """Items shaped like EgoPlanningDataset's: the ego channel's brightness s sets the speed
    (2 + 8 s m/s, straight ahead), so the mapping is learnable; the last ``missing`` waypoints of
    odd items are unavailable."""

    def __init__(self, size: int, seed: int, image_size: int = 32, missing: int = 2) -> None:
        generator = torch.Generator().manual_seed(seed)
        self.speed_code = torch.rand(size, generator=generator)
        self.noise = torch.rand(size, 5, image_size, image_size, generator=generator) * 0.1
        self.missing = missing

    def __len__(self) -> int:
        return len(self.speed_code)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        s = self.speed_code[index]
        image = self.noise[index].clone()
        image[1] += s
        availability = torch.ones(12)
        if index % 2:
            availability[12 - self.missing :] = 0.0
        return {
            "image": image,
            "target_positions": torch.stack([TIMES_S * (2 + 8 * s), torch.zeros(12)], dim=-1),
            "target_yaws": torch.zeros(12, 1),
            "target_availabilities": availability,
        }


class CrashingDataset(SyntheticPlanningDataset):
    """Raises after ``crash_after`` item reads: a process dying mid-epoch."""

    def __init__(self, *args, crash_after: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.reads_left = crash_after

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        self.reads_left -= 1
        if self.reads_left < 0:
            raise RuntimeError("simulated crash")
        return super().__getitem__(index)


def small_config(out_dir: Path, **changes) -> TrainConfig:
    fields = dict(
        network="bcssn",
        network_overrides=SMALL_BCSSN,
        out_dir=out_dir,
        epochs=4,
        batch_size=8,
        lr=3e-3,
        progress=False,
        seed=0,
    )
    return TrainConfig(**(fields | changes))


def test_loss_ignores_unavailable_waypoints() -> None:
    prediction = torch.zeros(1, 12, 3)
    target = torch.zeros(1, 12, 3)
    target[0, 11] = 100.0  # wildly wrong, but unavailable
    target[0, 0, 0] = 2.0
    availability = torch.ones(1, 12)
    availability[0, 11] = 0.0
    assert availability_weighted_mse(prediction, target, availability).item() == pytest.approx(4.0 / 36)


def test_loss_weights_scale_each_coordinate() -> None:
    prediction = torch.zeros(2, 12, 3)
    target = torch.zeros(2, 12, 3)
    target[..., 0], target[..., 1], target[..., 2] = 1.0, 2.0, 3.0  # squared errors 1, 4, 9
    availability = torch.ones(2, 12)
    assert availability_weighted_mse(prediction, target, availability, (1.0, 0.0, 0.0)).item() == pytest.approx(1 / 3)
    assert availability_weighted_mse(prediction, target, availability, (0.0, 10.0, 0.0)).item() == pytest.approx(40 / 3)
    assert availability_weighted_mse(prediction, target, availability, (1.0, 10.0, 10.0)).item() == pytest.approx(
        131 / 3
    )


def test_cosine_schedule() -> None:
    assert cosine_factor(0, 100, 0, 0.01) == 1.0
    assert cosine_factor(100, 100, 0, 0.01) == pytest.approx(0.01)
    assert cosine_factor(50, 100, 0, 0.0) == pytest.approx(0.5)
    assert [cosine_factor(s, 100, 4, 0.0) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    factors = [cosine_factor(s, 100, 4, 0.0) for s in range(4, 101)]
    assert factors == sorted(factors, reverse=True)
    # A time budget half used at 10 % of the steps: the schedule follows the time.
    assert cosine_factor(10, 100, 0, 0.0, time_fraction=0.5) == pytest.approx(0.5)
    assert cosine_factor(10, 100, 0, 0.01, time_fraction=1.0) == pytest.approx(0.01)


def test_seeded_subset_is_reproducible() -> None:
    data = SyntheticPlanningDataset(50, seed=0)
    first, second = seeded_subset(data, 10, seed=3), seeded_subset(data, 10, seed=3)
    assert len(first) == 10 and first.indices == second.indices
    assert seeded_subset(data, 10, seed=4).indices != first.indices
    assert seeded_subset(data, 500, seed=3) is data


def test_training_learns_and_writes_its_files(tmp_path: Path) -> None:
    config = small_config(tmp_path, epochs=8, lr=1e-2)
    result = train(config, SyntheticPlanningDataset(64, 0), SyntheticPlanningDataset(16, 1))
    assert result.epochs_completed == 8 and result.stop_reason == "epochs"
    log = [json.loads(line) for line in (tmp_path / LOG_NAME).read_text().splitlines()]
    assert [r["epoch"] for r in log] == list(range(1, 9))
    assert {"train_loss", "val_loss", "lr", "epoch_time_s"} <= set(log[0])
    assert log[-1]["val_loss"] < 0.2 * log[0]["val_loss"]
    assert result.best_val_loss == min(r["val_loss"] for r in log)
    info = read_checkpoint_info(result.best_checkpoint)
    assert info.network == "bcssn" and info.network_config["bifr_grid"] == 8
    assert info.metadata["metrics"]["val_loss"] == result.best_val_loss
    assert info.metadata["training"]["lr"] == 1e-2
    assert not list(tmp_path.glob(".*tmp"))  # no temp files left by the atomic writes


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = create_network("bcssn", **SMALL_BCSSN)
    for branch in model.bifr.branches:  # leave the zero-initialised BIFR output path non-trivial
        torch.nn.init.normal_(branch.fc2.weight, std=0.1)
    model.eval()
    path = tmp_path / "net.safetensors"
    save_checkpoint(path, model, "bcssn", {"note": "round trip"})
    loaded, info = load_checkpoint(path)
    x = torch.rand(2, 5, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded(x), model(x))
    assert info.metadata["note"] == "round trip"
    assert info.metadata["output"]["fields"] == ["x_m", "y_m", "yaw_rad"]


def test_create_model_builds_by_name_and_loads_a_checkpoint(tmp_path: Path) -> None:
    torch.manual_seed(0)
    trained = create_model("bcssn", **SMALL_BCSSN)
    for branch in trained.bifr.branches:
        torch.nn.init.normal_(branch.fc2.weight, std=0.1)
    path = tmp_path / "net.safetensors"
    save_checkpoint(path, trained, "bcssn", {})
    fresh = create_model("bcssn", **SMALL_BCSSN)
    loaded = create_model("bcssn", checkpoint=path)  # the saved config, not the default one
    x = torch.rand(2, 5, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded.eval()(x), trained.eval()(x))
        assert not torch.equal(fresh.eval()(x), trained(x))
    with pytest.raises(ValueError, match="holds a 'bcssn' network, not 'resnet50'"):
        create_model("resnet50", checkpoint=path)
    with pytest.raises(RuntimeError, match="size mismatch"):  # an override that changes the architecture
        create_model("bcssn", checkpoint=path, stem_channels=(16, 8, 8))
    with pytest.raises(FileNotFoundError, match="missing.json"):
        create_model("bcssn", checkpoint=tmp_path / "missing.safetensors")


def test_atomic_write_replaces_whole_files(tmp_path: Path) -> None:
    target = tmp_path / "f.bin"
    atomic_write(target, b"old")
    atomic_write(target, b"new contents")
    assert target.read_bytes() == b"new contents"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_resume_after_a_crash_matches_an_uninterrupted_run(tmp_path: Path) -> None:
    val = SyntheticPlanningDataset(16, 1)
    whole = train(small_config(tmp_path / "whole", epochs=3), SyntheticPlanningDataset(32, 0), val)

    # 32 reads per epoch: dies in epoch 2, after epoch 1's state was written.
    crashing = CrashingDataset(32, 0, crash_after=40)
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(small_config(tmp_path / "split", epochs=3), crashing, val)
    assert load_state(tmp_path / "split" / STATE_NAME)["progress"]["epoch"] == 1
    with pytest.raises(FileExistsError):
        train(small_config(tmp_path / "split", epochs=3), SyntheticPlanningDataset(32, 0), val)
    resumed = train(small_config(tmp_path / "split", epochs=3, resume=True), SyntheticPlanningDataset(32, 0), val)

    assert resumed.epochs_completed == 3 and [r["epoch"] for r in resumed.history] == [2, 3]
    expected_val = [r["val_loss"] for r in whole.history[1:]]
    assert [r["val_loss"] for r in resumed.history] == pytest.approx(expected_val, rel=1e-5)
    final_whole = load_state(tmp_path / "whole" / STATE_NAME)["model"]
    final_split = load_state(tmp_path / "split" / STATE_NAME)["model"]
    for key, value in final_whole.items():
        torch.testing.assert_close(final_split[key], value, rtol=1e-5, atol=1e-6)
    log = (tmp_path / "split" / LOG_NAME).read_text().splitlines()
    assert [json.loads(line)["epoch"] for line in log] == [1, 2, 3]


def test_time_budget_stops_after_the_current_step(tmp_path: Path) -> None:
    config = small_config(tmp_path, max_minutes=1e-6, epochs=50)
    result = train(config, SyntheticPlanningDataset(64, 0), SyntheticPlanningDataset(8, 1))
    assert result.stop_reason == "time" and result.epochs_completed == 1
    assert result.history[0]["lr"] == pytest.approx(3e-3 * 0.01)  # annealed to the floor by the deadline
    assert result.best_checkpoint.is_file()


def test_early_stopping_waits_for_patience(tmp_path: Path) -> None:
    # Validation targets that contradict the training ones: val loss rises as training fits.
    class Contradicting(SyntheticPlanningDataset):
        def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
            item = super().__getitem__(index)
            item["target_positions"] = -item["target_positions"]
            return item

    config = small_config(tmp_path, epochs=30, patience=2, lr=1e-2)
    result = train(config, SyntheticPlanningDataset(64, 0), Contradicting(16, 1))
    assert result.stop_reason == "patience"
    losses = [r["val_loss"] for r in result.history]
    best_epoch = losses.index(min(losses))
    assert result.epochs_completed == best_epoch + 1 + 2
    again = train(config.model_copy(update={"resume": True}), SyntheticPlanningDataset(64, 0), Contradicting(16, 1))
    assert again.stop_reason == "patience" and again.history == []  # a stopped run stays stopped


def _ddp_worker(rank: int, world_size: int, port: int, config: TrainConfig) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world_size)
    )
    torch.set_num_threads(1)
    train(config, SyntheticPlanningDataset(32, 0), SyntheticPlanningDataset(10, 1))


@pytest.mark.slow
def test_ddp_two_gloo_processes_equal_one_process_with_twice_the_batch(tmp_path: Path) -> None:
    """2 ranks x batch 4 see the same samples per step as 1 process x batch 8: same gradients."""
    common = dict(network="vit_tiny", network_overrides=SMALL_VIT, epochs=2, progress=False, device="cpu")
    ddp_config = small_config(tmp_path / "ddp", batch_size=4, **common)
    mp.spawn(_ddp_worker, args=(2, free_port(), ddp_config), nprocs=2, join=True)
    single_config = small_config(tmp_path / "single", batch_size=8, **common)
    single = train(single_config, SyntheticPlanningDataset(32, 0), SyntheticPlanningDataset(10, 1))

    log = [json.loads(line) for line in (tmp_path / "ddp" / LOG_NAME).read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2]  # written once, by rank 0 only
    assert [r["val_loss"] for r in log] == pytest.approx([r["val_loss"] for r in single.history], rel=1e-4)
    ddp_state = load_state(tmp_path / "ddp" / STATE_NAME)
    single_state = load_state(tmp_path / "single" / STATE_NAME)
    assert ddp_state["model"].keys() == single_state["model"].keys()
    for key, value in single_state["model"].items():
        expected, actual = value, ddp_state["model"][key]
        if key.endswith("qkv.bias"):
            # The key bias has an exactly zero true gradient (softmax is shift-invariant), so Adam
            # turns float noise there into lr-sized steps; compare only the query and value biases.
            dim = SMALL_VIT["dim"]
            query_and_value = torch.cat([torch.arange(dim), torch.arange(2 * dim, 3 * dim)])
            expected, actual = expected[query_and_value], actual[query_and_value]
        torch.testing.assert_close(actual, expected, rtol=1e-4, atol=1e-5)
