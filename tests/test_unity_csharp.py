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
from pathlib import Path

import numpy as np
import pytest
from conftest import require_csharp

from bridge import csharp_client as csharp
from bridge.unity_client import UnityAgent, UnityBody, UnityLane, agent_box, ego_state, lane
from unity_protocol.codec import encode
from unity_protocol.messages import AgentLabel, MapMessage, Observation

GOLDEN = Path(__file__).resolve().parents[1] / "unity_protocol" / "golden"


@pytest.fixture(scope="module")
def toolchain() -> dict[str, str]:
    return require_csharp(lambda: {name: csharp.tool(name) for name in csharp.TOOLS})


def _write_reference_client_bytes(directory: Path) -> None:
    """The scene of the C# ReferenceClientBytesTests, converted and encoded by the Python reference client."""
    half_turn = np.array([0.0, 1.0, 0.0, 0.0])
    ego = UnityBody(
        position=np.array([1.5, 0.25, 10.0]),
        velocity=np.array([0.5, 0.0, 8.0]),
        angular_velocity=np.array([0.0, 0.25, 0.0]),
    )
    agents = [
        UnityAgent(
            UnityBody(
                position=np.array([-2.0, 0.5, 30.0]), rotation_xyzw=half_turn, velocity=np.array([0.0, 0.0, -6.0])
            ),
            3,
            4.0,
            1.8,
            AgentLabel.TRUCK,
        ),
        UnityAgent(UnityBody(position=np.array([3.5, 0.0, 15.0])), 4, 0.75, 0.75, AgentLabel.PEDESTRIAN),
    ]
    version = csharp.package_protocol_version()  # the bytes the package writes carry its own version
    observation = Observation(
        protocol_version=version,
        world_id="unity-ref",
        episode_id=2,
        step=7,
        sim_time_s=0.75,
        ego=ego_state(ego, 4.5, 1.9, -5.0),
        agents=[agent_box(a) for a in agents],
    )
    lanes = [
        UnityLane("main", np.array([[0.0, 0.0, -50.0], [0.0, 0.0, 800.0]]), 3.5, ["next"]),
        UnityLane("cross", np.array([[-100.0, 0.0, 200.0], [100.0, 0.0, 200.0]]), 3.0),
    ]
    road = MapMessage(
        protocol_version=version, world_id="unity-ref", episode_id=2, lanes=[lane(x) for x in lanes], route=["main"]
    )
    directory.mkdir()
    (directory / "observation.bin").write_bytes(encode(observation))
    (directory / "map.bin").write_bytes(encode(road))


@pytest.mark.csharp
def test_csharp_package_tests_pass(toolchain: dict[str, str], tmp_path: Path) -> None:
    runtime = csharp.compile_runtime(tmp_path)
    tests = require_csharp(lambda: csharp.compile_nunit_tests(runtime, csharp.PACKAGE / "Tests", "Bcssn.Sim.Tests"))
    _write_reference_client_bytes(tmp_path / "reference")
    env = {**os.environ, "BCSSN_GOLDEN_DIR": str(GOLDEN), "BCSSN_REFERENCE_DIR": str(tmp_path / "reference")}
    result = csharp.run_nunit(tests, env)
    assert result.passed, f"C# tests failed:\n{result.output}"
    assert result.total >= 100, f"only {result.total} C# tests ran; the package's tests went missing:\n{result.output}"


@pytest.mark.csharp
def test_monobehaviours_compile_against_the_unity_api(toolchain: dict[str, str], tmp_path: Path) -> None:
    unity_engine = tmp_path / "UnityEngine.dll"
    subset = csharp.PACKAGE / "Tests~" / "UnityEngineSubset.cs"
    csharp.compile_csharp(
        [toolchain["mcs"], "-target:library", f"-out:{unity_engine}", str(subset)], "compiling the UnityEngine subset"
    )
    flags = ["-define:UNITY_5_3_OR_NEWER", f"-r:{unity_engine}", f"-out:{tmp_path / 'Runtime.dll'}"]
    csharp.compile_csharp(
        csharp.mcs_command() + flags + csharp.sources(csharp.PACKAGE / "Runtime"),
        "compiling Runtime with Runtime/Unity",
    )


def test_every_package_asset_has_a_unity_meta_file() -> None:
    """Unity ignores assets without a .meta file in a package installed from git (an immutable package)."""
    package = csharp.PACKAGE
    assets = [
        p
        for p in package.rglob("*")
        if p.suffix != ".meta" and not any(part.endswith("~") for part in p.relative_to(package).parts)
    ]
    missing = [str(p.relative_to(package)) for p in assets if not p.with_name(p.name + ".meta").is_file()]
    assert not missing, f"add .meta files (any unique guid) for: {missing}"
    guids = [
        line.split()[1]
        for p in package.rglob("*.meta")
        for line in p.read_text().splitlines()
        if line.startswith("guid:")
    ]
    assert len(guids) == len(set(guids)), "two .meta files share a guid"
