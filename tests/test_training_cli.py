"""``bcssn-sim train`` end to end on the real l5kit sample (EgoPlanningDataset), then resumed."""

import json
from pathlib import Path

import pytest
from train_cli import run_train, tiny_train_argv

from model.networks.checkpoint import read_checkpoint_info

pytestmark = pytest.mark.usefixtures("one_thread")


def test_train_command_on_the_real_sample(l5kit_sample_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    tiny = ("stage_depths=[1,1,1,1]", "stage_channels=[16,16,32,32]", "stage_heads=[1,1,2,2]")
    common = tiny_train_argv("bcssn", l5kit_sample_path, out, *tiny)
    assert run_train(common + ["--epochs", "1"]) == 0
    assert run_train(common + ["--epochs", "2", "--resume"]) == 0  # extend the finished run by one epoch
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2]
    info = read_checkpoint_info(out / "best.safetensors")
    assert info.network_config["stage_channels"] == [16, 16, 32, 32]
    assert info.metadata["train_samples"] == 16
