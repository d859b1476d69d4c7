"""Shared fixtures. The real l5kit sample lives outside the repository (see ../shared/data/README.md)."""

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
L5KIT_SAMPLE_ENV = "BCSSN_L5KIT_SAMPLE"
L5KIT_SAMPLE_DEFAULT = REPO_ROOT.parent / "shared" / "data" / "l5kit_sample" / "single_scene.zarr"


def under_ci() -> bool:
    """CI sets CI=true and lays ../shared beside its clone: nothing may be skipped there."""
    return os.environ.get("CI", "").lower() in ("1", "true")


def require_csharp(probe):
    """``probe()`` (which looks for part of the C# toolchain), or a test failure that says what to install.
    BCSSN_SKIP_CSHARP=1 skips instead, except under CI, where the C# tests must run."""
    from bridge.csharp_client import CSharpUnavailable

    if os.environ.get("BCSSN_SKIP_CSHARP") == "1":
        if under_ci():
            pytest.fail("BCSSN_SKIP_CSHARP=1 is refused under CI: the C# tests must run there")
        pytest.skip("BCSSN_SKIP_CSHARP=1: C# tests skipped")
    try:
        return probe()
    except CSharpUnavailable as exc:
        pytest.fail(f"{exc} (or set BCSSN_SKIP_CSHARP=1 to skip the C# tests)")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test that reads the l5kit sample (through the fixture below, directly or by another fixture) is
    marked ``l5kit``, so that ``-m "not l5kit"`` (make test-fast) deselects it without a mark kept by hand."""
    for item in items:
        if "l5kit_sample_path" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.l5kit)


@pytest.fixture(scope="session")
def l5kit_sample_path() -> Path:
    """Path of the real one-scene l5kit zarr. Where it is not on the machine the test skips, except under
    CI, where a missing sample is a failure (so these tests cannot pass there by skipping)."""
    path = Path(os.environ.get(L5KIT_SAMPLE_ENV, L5KIT_SAMPLE_DEFAULT))
    if not (path / "frames" / ".zarray").is_file():
        message = f"l5kit sample not found at {path} (set {L5KIT_SAMPLE_ENV} to its single_scene.zarr)"
        if under_ci():
            pytest.fail(f"{message}; CI must have ../shared beside its clone")
        pytest.skip(message)
    return path


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op thread: on a shared 2-core runner, 2 spinning OpenMP threads run ~9x slower.
    Torch modules opt in with ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    import torch  # here, so that collecting the tests that do not use torch does not import it

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
