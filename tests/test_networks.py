"""Every registered network: shapes, counts, config validation, an overfit, inference-form equality."""

import pytest
import torch
from pydantic import ValidationError
from torch.utils.flop_counter import FlopCounterMode

from model.networks import count_flops, count_parameters, create_network, list_networks, prepare_for_inference
from model.networks.bcssn import BIFR, BCSSNConfig
from model.networks.profile import _EXTRA_FORMULAS

pytestmark = pytest.mark.usefixtures("one_thread")

# Small variants for mechanics tests (64x64 inputs); the defaults are tested at 224x224 below.
SMALL: dict[str, dict] = {
    "bcssn": dict(
        bifr_grid=16,
        stem_channels=(8, 8, 16),
        stage_channels=(16, 16, 32, 32),
        stage_heads=(1, 1, 2, 2),
        kv_reduction=(4, 2, 1, 1),
        projection_dim=32,
    ),
    "resnet50": dict(width=8, depths=(1, 1, 1, 1), head_hidden=None),
    "repvgg_a0": dict(depths=(1, 1, 2, 1), widths=(8, 8, 16, 32)),
    "vit_tiny": dict(image_size=64, patch_size=16, dim=32, depth=2, heads=2),
}


def randomize_batchnorm(model: torch.nn.Module, seed: int) -> None:
    """Non-trivial BN statistics and affine terms, so that folding BN is actually exercised."""
    generator = torch.Generator().manual_seed(seed)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            shape = module.running_mean.shape
            module.running_mean.copy_(torch.randn(shape, generator=generator) * 0.1)
            module.running_var.copy_(torch.rand(shape, generator=generator) + 0.5)
            module.weight.data.copy_(torch.rand(shape, generator=generator) + 0.5)
            module.bias.data.copy_(torch.randn(shape, generator=generator) * 0.1)


def test_registry_names() -> None:
    assert list_networks() == ["bcssn", "bcssn_s", "bcssn_t", "repvgg_a0", "resnet50", "vectorized", "vit_tiny"]
    assert list_networks(raster_only=True) == ["bcssn", "bcssn_s", "bcssn_t", "repvgg_a0", "resnet50", "vit_tiny"]


@pytest.mark.parametrize("name", ["bcssn", "resnet50", "repvgg_a0", "vit_tiny"])
def test_default_forward_at_224(name: str) -> None:
    torch.manual_seed(0)
    model = create_network(name).eval()
    with torch.no_grad():
        out = model(torch.rand(2, 5, 224, 224))
    assert out.shape == (2, 12, 3)
    assert torch.isfinite(out).all()
    assert count_parameters(model) > 0


def test_default_sizes() -> None:
    """BCSSN stays CPU-trainable; ResNet-50 is the real one (25.5 M backbone + l5kit's 2048-4096-36 head)."""
    bcssn, resnet = create_network("bcssn"), create_network("resnet50")
    assert 300_000 < count_parameters(bcssn) < 2_000_000
    assert count_parameters(resnet) == 32_054_500
    assert count_flops(bcssn) < count_flops(resnet) / 10


def test_lstm_flops_are_counted() -> None:
    lstm = torch.nn.LSTM(40, 16, batch_first=True, bidirectional=True)
    counter = FlopCounterMode(display=False, custom_mapping=_EXTRA_FORMULAS)
    with torch.no_grad(), counter:
        lstm(torch.zeros(3, 7, 40))
    assert counter.get_total_flops() == 2 * 2 * 3 * 7 * 4 * 16 * (40 + 16)  # directions, MAC, B, T, gates


def test_unknown_or_inconsistent_config_is_rejected() -> None:
    with pytest.raises(ValidationError):
        create_network("bcssn", stage_widths=(8,))
    with pytest.raises(ValidationError):
        create_network("bcssn", channel_groups=((0, 1), (1, 2, 3, 4)))
    with pytest.raises(KeyError, match="unknown network"):
        create_network("resnet51")


def test_bifr_starts_as_identity_and_keeps_groups_apart() -> None:
    torch.manual_seed(0)
    bifr = BIFR(BCSSNConfig(bifr_grid=8))
    x = torch.rand(2, 5, 32, 32)
    assert torch.equal(bifr(x), x)
    for branch in bifr.branches:
        torch.nn.init.normal_(branch.fc2.weight, std=0.1)
    changed = x.clone()
    changed[:, 0] = 0.0  # only the agents sub-graph differs
    delta = (bifr(changed) - bifr(x)).abs().amax(dim=(0, 2, 3))
    assert delta[0] > 0
    assert torch.all(delta[1:] == 0)


@pytest.mark.parametrize("name", list(SMALL))
@pytest.mark.slow
def test_overfits_a_tiny_dataset(name: str) -> None:
    torch.manual_seed(0)
    model = create_network(name, **SMALL[name])
    # Per-sample channel gains make the 8 rasters globally distinct, not just different noise.
    images = torch.rand(8, 5, 64, 64) * torch.rand(8, 5, 1, 1)
    targets = torch.randn(8, 12, 3)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(120):
        loss = ((model(images) - targets) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0], (losses[0], losses[-1])


@pytest.mark.parametrize("name", list(SMALL))
def test_inference_form_gives_the_same_outputs(name: str) -> None:
    """BN folding (all) and RepVGG's branch fusion change the graph, not the function (eval mode)."""
    torch.manual_seed(0)
    model = create_network(name, **SMALL[name])
    randomize_batchnorm(model, seed=1)
    model.eval()
    x = torch.rand(3, 5, 64, 64)
    with torch.no_grad():
        before = model(x)
        prepare_for_inference(model)
        after = model(x)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    torch.testing.assert_close(after, before, atol=1e-5, rtol=1e-4)


def test_repvgg_fuses_to_single_3x3_convs() -> None:
    torch.manual_seed(0)
    model = create_network("repvgg_a0", **SMALL["repvgg_a0"])
    randomize_batchnorm(model, seed=2)
    model.eval()
    x = torch.rand(2, 5, 64, 64)
    with torch.no_grad():
        before = model(x)
        model.reparameterize()
        after = model(x)
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == sum(SMALL["repvgg_a0"]["depths"])
    assert all(c.kernel_size == (3, 3) for c in convs)
    torch.testing.assert_close(after, before, atol=1e-5, rtol=1e-4)
