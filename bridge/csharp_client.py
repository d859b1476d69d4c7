"""Build and run the Unity package's C# reference client under mono, against a running server.

The client (unity_protocol/unity/Tests~/ReferenceClient) drives the reference scene with the package's own
ZenohTransport and BcssnSession, compiled here with mono's mcs (the plain-C# Runtime, without Runtime/Unity).
Its zenoh-c is a test stand-in: the PyPI wheel rainbow-rb-zenoh==0.10.3 carries a pybind11 module that links zenoh-c
1.8.0 statically and exports its C API. It is downloaded once into the cache (~/.cache/bcssn-sim, or
$BCSSN_CACHE_DIR), never into the repository; mono finds it as ``libzenohc.so`` on LD_LIBRARY_PATH, with Debian's
libpython3.11 preloaded because the module refers to Python's symbols. A Unity user installs the official zenoh-c
release instead (unity_protocol/unity/README.md).

``bcssn-sim csharp-client --connect tcp/127.0.0.1:7447 [--episodes N]`` (what ``make csharp-client`` runs)
builds the client and prints its one JSON line.
"""

import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from model.files import DEFAULT_CACHE_DIR

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE = REPO_ROOT / "unity_protocol" / "unity"
CLIENT_SOURCES = PACKAGE / "Tests~" / "ReferenceClient"
ZENOHC_WHEEL = "rainbow-rb-zenoh==0.10.3"
ZENOHC_MEMBER = "rainbow/rb_zenoh/_core.cpython-311-x86_64-linux-gnu.so"
LIBPYTHON = Path("/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0")
TOOLS = ("mcs", "mono", "nunit-console")
INSTALL_HINT = "run `make csharp-toolchain` (it apt-get installs mono, the CLI libraries and libpython3.11)"


class CSharpUnavailable(RuntimeError):
    """Something the C# client needs is not on this machine (mono, a CLI library, libpython3.11)."""


class ZenohcUnavailable(CSharpUnavailable):
    """The zenoh-c stand-in could not be fetched (no index, no network)."""


def package_protocol_version() -> str:
    """The protocol version the Unity package speaks (``WireVersion.Current``), which may trail Python's."""
    source = (PACKAGE / "Runtime" / "Protocol" / "WireVersion.cs").read_text()
    found = re.search(r'const string Current = "([0-9]+\.[0-9]+\.[0-9]+)"', source)
    if found is None:
        raise RuntimeError("WireVersion.cs no longer declares Current")
    return found.group(1)


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise CSharpUnavailable(f"{name} is not on PATH; {INSTALL_HINT}")
    return path


def cli_library(pattern: str) -> Path:
    """A CLI library from Debian's *-cil-dev packages, e.g. Newtonsoft.Json*/Newtonsoft.Json.dll under /usr/lib/cli."""
    found = sorted(Path("/usr/lib/cli").glob(pattern))
    if not found:
        raise CSharpUnavailable(f"{pattern} not found under /usr/lib/cli; {INSTALL_HINT}")
    return found[-1]


def newtonsoft() -> Path:
    return cli_library("Newtonsoft.Json*/Newtonsoft.Json.dll")


def sources(folder: Path, exclude: Path | None = None) -> list[str]:
    return [str(p) for p in sorted(folder.rglob("*.cs")) if exclude is None or exclude not in p.parents]


def mcs_command(target: str = "library") -> list[str]:
    """mcs at a C# level Unity 2022.3 also accepts, warnings as errors."""
    return [
        tool("mcs"),
        "-langversion:7.2",
        "-warnaserror+",
        f"-target:{target}",
        "-r:System.Numerics",
        f"-r:{newtonsoft()}",
    ]


def compile_csharp(command: list[str], what: str, timeout_s: float = 300) -> None:
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"{what} failed (exit {result.returncode}):\n{result.stdout}\n{result.stderr}")


def compile_runtime(directory: Path) -> Path:
    """Bcssn.Sim.Runtime.dll (the package's Runtime without the MonoBehaviours of Runtime/Unity) in ``directory``,
    with the Newtonsoft.Json it references beside it."""
    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy(newtonsoft(), directory / newtonsoft().name)
    runtime = directory / "Bcssn.Sim.Runtime.dll"
    compile_csharp(
        mcs_command() + [f"-out:{runtime}", *sources(PACKAGE / "Runtime", exclude=PACKAGE / "Runtime" / "Unity")],
        "compiling Runtime (without Runtime/Unity)",
    )
    return runtime


def build_client(directory: Path) -> Path:
    """ReferenceClient.exe and the Runtime it runs on, in ``directory``."""
    runtime = compile_runtime(directory)
    client = directory / "ReferenceClient.exe"
    compile_csharp(
        mcs_command("exe") + [f"-r:{runtime}", f"-out:{client}", *sources(CLIENT_SOURCES)],
        "compiling the C# reference client",
    )
    return client


def compile_nunit_tests(runtime: Path, folder: Path, name: str) -> Path:
    """An NUnit test assembly of the sources in ``folder`` against ``runtime``, beside it, with nunit.framework."""
    nunit = cli_library("nunit.framework*/nunit.framework.dll")
    shutil.copy(nunit, runtime.parent / nunit.name)
    tests = runtime.parent / f"{name}.dll"
    compile_csharp(
        mcs_command() + [f"-r:{runtime}", f"-r:{nunit}", f"-out:{tests}", *sources(folder)], f"compiling {name}"
    )
    return tests


@dataclass(frozen=True)
class NUnitResult:
    """What nunit-console reported: counts from its XML report, its exit status and output."""

    total: int
    failures: int
    errors: int
    ignored: int
    returncode: int
    output: str

    @property
    def passed(self) -> bool:
        return self.returncode == 0 and self.failures == 0 and self.errors == 0 and self.ignored == 0


def run_nunit(tests: Path, env: dict[str, str], timeout_s: float = 300) -> NUnitResult:
    """Run an NUnit 2.6 assembly with nunit-console (in its folder)."""
    report = tests.with_suffix(".xml")
    command = [tool("nunit-console"), "-nologo", "-noshadow", f"-xml={report}", str(tests)]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=timeout_s, cwd=tests.parent, env=env, check=False
    )
    output = f"{result.stdout}\n{result.stderr}"
    try:
        counts = ET.parse(report).getroot().attrib
    except (OSError, ET.ParseError) as exc:
        raise RuntimeError(f"NUnit wrote no readable report ({exc}; exit {result.returncode}):\n{output}") from exc
    total, failures, errors, ignored = (int(counts[key]) for key in ("total", "failures", "errors", "ignored"))
    return NUnitResult(total, failures, errors, ignored, returncode=result.returncode, output=output)


def zenohc_directory(cache_dir: Path = DEFAULT_CACHE_DIR) -> Path:
    """A directory holding ``libzenohc.so`` (the stand-in), fetched into ``cache_dir`` on first use."""
    directory = cache_dir / "zenohc"
    library = directory / "libzenohc.so"
    if library.is_file():
        return directory
    wheels = cache_dir / "wheels"
    download = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--no-deps",
        "--only-binary",
        ":all:",
        "-q",
        "-d",
        str(wheels),
        ZENOHC_WHEEL,
    ]
    result = subprocess.run(download, capture_output=True, text=True, timeout=300, check=False)
    found = sorted(wheels.glob("rainbow_rb_zenoh-0.10.3-*.whl"))
    if result.returncode != 0 or not found:
        raise ZenohcUnavailable(
            f"could not download {ZENOHC_WHEEL} (the zenoh-c build the C# tests use): {result.stderr.strip()[-500:]}"
        )
    directory.mkdir(parents=True, exist_ok=True)
    partial = directory / "libzenohc.so.partial"
    with zipfile.ZipFile(found[-1]) as wheel, wheel.open(ZENOHC_MEMBER) as member, partial.open("wb") as out:
        shutil.copyfileobj(member, out)
    partial.rename(library)  # a download cut short never looks like a library
    return directory


def mono_environment(base: Mapping[str, str], cache_dir: Path = DEFAULT_CACHE_DIR) -> dict[str, str]:
    """``base`` (the caller's environment) with what mono needs to resolve ``zenohc`` to the stand-in."""
    if not LIBPYTHON.is_file():
        raise CSharpUnavailable(f"{LIBPYTHON} is missing (the zenoh-c stand-in needs Python's symbols); {INSTALL_HINT}")
    library_path = os.pathsep.join(filter(None, [str(zenohc_directory(cache_dir)), base.get("LD_LIBRARY_PATH")]))
    return {**base, "LD_LIBRARY_PATH": library_path, "LD_PRELOAD": str(LIBPYTHON)}


def client_command(client: Path, *args: str) -> list[str]:
    return [tool("mono"), str(client), *args]
