"""ONNX export: onnxruntime matches torch for every network (inference form, dynamic batch)."""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import onnx
import pytest
import torch

from bcssn_sim.cli.export import configure as configure_export
from model.networks import create_network
from model.networks.checkpoint import save_checkpoint
from model.networks.onnx_export import export_onnx, onnx_max_abs_error

# 64x64 variants for the baselines' export mechanics; BCSSN is exported at its real size.
SMALL = {
    "resnet50": dict(width=8, depths=(1, 1, 1, 1), head_hidden=None),
    "repvgg_a0": dict(depths=(1, 1, 2, 1), widths=(8, 8, 16, 32)),
    "vit_tiny": dict(image_size=64, patch_size=16, dim=32, depth=2, heads=2),
}


pytestmark = pytest.mark.usefixtures("one_thread")


def trained_looking(model: torch.nn.Module, seed: int) -> torch.nn.Module:
    """Non-trivial BN statistics and a non-zero BIFR output layer, so every path shows in the parity."""
    generator = torch.Generator().manual_seed(seed)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.copy_(torch.randn(module.running_mean.shape, generator=generator) * 0.1)
            module.running_var.copy_(torch.rand(module.running_var.shape, generator=generator) + 0.5)
        if isinstance(module, torch.nn.Linear) and not module.weight.any():
            module.weight.data.normal_(0.0, 0.05, generator=generator)
    return model.eval()


@pytest.mark.slow
def test_bcssn_default_onnx_matches_torch(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = trained_looking(create_network("bcssn"), seed=1)
    path = export_onnx(model, tmp_path / "bcssn.onnx", {"network": "bcssn"})
    assert onnx_max_abs_error(model, path, batch=3) < 1e-4  # exported with batch 2: the batch is dynamic
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert json.loads(props["network"]) == "bcssn"


@pytest.mark.parametrize("name", list(SMALL))
def test_baseline_onnx_matches_torch(name: str, tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = trained_looking(create_network(name, **SMALL[name]), seed=2)
    path = export_onnx(model, tmp_path / f"{name}.onnx", {"network": name}, image_size=64)
    assert onnx_max_abs_error(model, path, batch=2, image_size=64) < 1e-4


@pytest.mark.slow
def test_export_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch.manual_seed(0)
    checkpoint = tmp_path / "best.safetensors"
    save_checkpoint(checkpoint, trained_looking(create_network("bcssn"), seed=3), "bcssn", {})
    parser = argparse.ArgumentParser()
    configure_export(parser)
    args = parser.parse_args(["--checkpoint", str(checkpoint), "--onnx", str(tmp_path / "out.onnx")])
    assert args.run(args) == 0
    assert (tmp_path / "out.onnx").is_file()
    assert "max |onnxruntime - torch|" in capsys.readouterr().out


@pytest.mark.slow
def test_export_does_not_warn_about_torchvision_operators(tmp_path: Path) -> None:
    """torchvision cannot sit beside this torch; the exporter's lines about its missing operators went to every
    `eval` user's terminal. Its own process: the exporter registers operators (and logs) once per process."""
    script = (
        "import sys; from pathlib import Path; from model.networks import create_network; "
        "from model.networks.onnx_export import export_onnx; "
        f"export_onnx(create_network('vit_tiny', **{SMALL['vit_tiny']!r}).eval(), Path(sys.argv[1]), {{}}, 64)"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "vit.onnx")], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "vit.onnx").is_file()
    assert "torchvision" not in done.stderr, done.stderr
