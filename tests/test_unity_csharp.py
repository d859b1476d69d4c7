"""The Unity package's C# tests (unity_protocol/unity/Tests), compiled with mono's mcs and run with NUnit.

The plain-C# parts of the package (protocol, codec, frames, session, transport) are compiled without
UnityEngine and their NUnit tests run. Runtime/Unity (the MonoBehaviours) needs Unity: here it is only
compiled, against Tests~/UnityEngineSubset.cs (Unity's signatures, no behaviour), which catches type and
signature errors but proves nothing about behaviour in Unity. The golden vectors the C# tests read are
the committed ones in unity_protocol/golden; the bytes of the Python reference client (bridge/unity_client.py)
for one Unity scene are written here and compared with the package's.

Needs Debian's mono-mcs, mono-runtime, libnewtonsoft-json-cil-dev, libnunit-cil-dev and nunit-console
(`make test` installs them). BCSSN_SKIP_CSHARP=1 skips this test instead.
"""

import os
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from bridge.unity_client import UnityAgent, UnityBody, UnityLane, agent_box, ego_state, lane
from conftest import under_ci
from unity_protocol.codec import encode
from unity_protocol.messages import AgentLabel, MapMessage, Observation

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = REPO_ROOT / "unity_protocol" / "unity"
GOLDEN = REPO_ROOT / "unity_protocol" / "golden"
INSTALL_HINT = ("the C# toolchain is missing: run the README's test command `make test` (it installs "
                "mono-mcs mono-runtime libnewtonsoft-json-cil-dev libnunit-cil-dev nunit-console), "
                "or set BCSSN_SKIP_CSHARP=1 to skip the C# tests")


def _library(pattern: str) -> Path:
    """A CLI library from Debian's *-cil-dev packages, e.g. /usr/lib/cli/nunit.framework-2.6.3/nunit.framework.dll."""
    found = sorted(Path("/usr/lib/cli").glob(pattern))
    if not found:
        pytest.fail(f"{pattern} not found under /usr/lib/cli; {INSTALL_HINT}")
    return found[-1]


def _run(command: list[str], what: str, timeout_s: float) -> subprocess.CompletedProcess:
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, check=False)
    if result.returncode != 0:
        pytest.fail(f"{what} failed (exit {result.returncode}):\n{result.stdout}\n{result.stderr}")
    return result


@pytest.fixture(scope="module")
def toolchain() -> dict[str, str]:
    if os.environ.get("BCSSN_SKIP_CSHARP") == "1":
        if under_ci():
            pytest.fail("BCSSN_SKIP_CSHARP=1 is refused under CI: the C# tests must run there")
        pytest.skip("BCSSN_SKIP_CSHARP=1: C# tests skipped")
    tools = {name: shutil.which(name) for name in ("mcs", "mono", "nunit-console")}
    missing = [name for name, path in tools.items() if path is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not on PATH; {INSTALL_HINT}")
    return tools


def _write_reference_client_bytes(directory: Path) -> None:
    """The scene of the C# ReferenceClientBytesTests, converted and encoded by the Python reference client."""
    half_turn = np.array([0.0, 1.0, 0.0, 0.0])
    ego = UnityBody(position=np.array([1.5, 0.25, 10.0]), velocity=np.array([0.5, 0.0, 8.0]),
                    angular_velocity=np.array([0.0, 0.25, 0.0]))
    agents = [
        UnityAgent(UnityBody(position=np.array([-2.0, 0.5, 30.0]), rotation_xyzw=half_turn,
                             velocity=np.array([0.0, 0.0, -6.0])), 3, 4.0, 1.8, AgentLabel.TRUCK),
        UnityAgent(UnityBody(position=np.array([3.5, 0.0, 15.0])), 4, 0.75, 0.75, AgentLabel.PEDESTRIAN),
    ]
    observation = Observation(world_id="unity-ref", episode_id=2, step=7, sim_time_s=0.75,
                              ego=ego_state(ego, 4.5, 1.9, -5.0), agents=[agent_box(a) for a in agents])
    lanes = [UnityLane("main", np.array([[0.0, 0.0, -50.0], [0.0, 0.0, 800.0]]), 3.5, ["next"]),
             UnityLane("cross", np.array([[-100.0, 0.0, 200.0], [100.0, 0.0, 200.0]]), 3.0)]
    road = MapMessage(world_id="unity-ref", episode_id=2, lanes=[lane(x) for x in lanes], route=["main"])
    directory.mkdir()
    (directory / "observation.bin").write_bytes(encode(observation))
    (directory / "map.bin").write_bytes(encode(road))


def _sources(folder: Path, exclude: Path | None = None) -> list[str]:
    return [str(p) for p in sorted(folder.rglob("*.cs")) if exclude is None or exclude not in p.parents]


def _mcs(toolchain: dict[str, str], newtonsoft: Path) -> list[str]:
    """mcs at a C# level Unity 2022.3 also accepts, warnings as errors."""
    return [toolchain["mcs"], "-langversion:7.2", "-warnaserror+", "-target:library", "-r:System.Numerics",
            f"-r:{newtonsoft}"]


def test_csharp_package_tests_pass(toolchain: dict[str, str], tmp_path: Path) -> None:
    newtonsoft = _library("Newtonsoft.Json*/Newtonsoft.Json.dll")
    nunit = _library("nunit.framework*/nunit.framework.dll")
    for dll in (newtonsoft, nunit):
        shutil.copy(dll, tmp_path / dll.name)
    runtime = tmp_path / "Bcssn.Sim.Runtime.dll"
    tests = tmp_path / "Bcssn.Sim.Tests.dll"
    common = _mcs(toolchain, newtonsoft)
    _run(common + [f"-out:{runtime}", *_sources(PACKAGE / "Runtime", exclude=PACKAGE / "Runtime" / "Unity")],
         "compiling Runtime (without Runtime/Unity)", 300)
    _run(common + [f"-r:{runtime}", f"-r:{nunit}", f"-out:{tests}", *_sources(PACKAGE / "Tests")],
         "compiling Tests", 300)

    report = tmp_path / "TestResult.xml"
    _write_reference_client_bytes(tmp_path / "reference")
    env = {**os.environ, "BCSSN_GOLDEN_DIR": str(GOLDEN), "BCSSN_REFERENCE_DIR": str(tmp_path / "reference")}
    command = [toolchain["nunit-console"], "-nologo", "-noshadow", f"-xml={report}", str(tests)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env, check=False)
    assert report.is_file(), f"NUnit wrote no report (exit {result.returncode}):\n{result.stdout}\n{result.stderr}"
    try:
        summary = ET.parse(report).getroot().attrib
    except ET.ParseError as exc:
        pytest.fail(f"NUnit's report is unreadable ({exc}); its output:\n{result.stdout}\n{result.stderr}")
    total, failures, errors, ignored = (int(summary[key]) for key in ("total", "failures", "errors", "ignored"))
    passed = result.returncode == 0 and failures == 0 and errors == 0 and ignored == 0
    assert passed, f"C# tests failed:\n{result.stdout}\n{result.stderr}"
    assert total >= 100, f"only {total} C# tests ran; the package's tests went missing:\n{result.stdout}"


def test_monobehaviours_compile_against_the_unity_api(toolchain: dict[str, str], tmp_path: Path) -> None:
    newtonsoft = _library("Newtonsoft.Json*/Newtonsoft.Json.dll")
    unity_engine = tmp_path / "UnityEngine.dll"
    subset = PACKAGE / "Tests~" / "UnityEngineSubset.cs"
    _run([toolchain["mcs"], "-target:library", f"-out:{unity_engine}", str(subset)],
         "compiling the UnityEngine subset", 300)
    flags = ["-define:UNITY_5_3_OR_NEWER", f"-r:{unity_engine}", f"-out:{tmp_path / 'Runtime.dll'}"]
    _run(_mcs(toolchain, newtonsoft) + flags + _sources(PACKAGE / "Runtime"),
         "compiling Runtime with Runtime/Unity", 300)


def test_every_package_asset_has_a_unity_meta_file() -> None:
    """Unity ignores assets without a .meta file in a package installed from git (an immutable package)."""
    assets = [p for p in PACKAGE.rglob("*")
              if p.suffix != ".meta" and not any(part.endswith("~") for part in p.relative_to(PACKAGE).parts)]
    missing = [str(p.relative_to(PACKAGE)) for p in assets if not p.with_name(p.name + ".meta").is_file()]
    assert not missing, f"add .meta files (any unique guid) for: {missing}"
    guids = [line.split()[1] for p in PACKAGE.rglob("*.meta")
             for line in p.read_text().splitlines() if line.startswith("guid:")]
    assert len(guids) == len(set(guids)), "two .meta files share a guid"
