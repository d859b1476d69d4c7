"""The dependency direction of the code, read from the source: every import statement of every module
(the lazy ones inside functions too: a cycle through a deferred import is still a cycle) must form a graph
without cycles, file by file and grouped by package, and the directions the architecture promises must hold."""

import ast
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOP_LEVEL = ("unity_protocol", "bridge", "server", "model", "calibration", "dynamics", "world", "bcssn_sim")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_names(source: str, module: str, is_package: bool) -> Iterator[str]:
    """Every dotted name an import statement in ``source`` (of ``module``) names: ``from a.b import c`` gives
    a.b.c (a module, or a name in module a.b: ``module_of`` tells), relative imports resolved against the
    module's package."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source, filename=module)):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            yield from (f"{base}.{alias.name}" for alias in node.names)


def our_modules() -> dict[str, Path]:
    """Every module of ours by dotted name (a package by its ``__init__``)."""
    return {module_name(path): path for package in TOP_LEVEL for path in sorted((ROOT / package).rglob("*.py"))}


MODULES = our_modules()


def module_of(name: str) -> str | None:
    """The module of ours that dotted ``name`` is or is in (model.raster.rasterize -> model.raster), or None.
    Importing a.b.c names module a.b.c, not the package a.b above it: a package's ``__init__`` is a node of its
    own, and a sibling importing a sibling does not depend on it."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if (candidate := ".".join(parts[:end])) in MODULES:
            return candidate
    return None


def dependency_graph(group: Callable[[str], str | None]) -> dict[str, set[str]]:
    """node -> the nodes it imports; ``group`` maps a module of ours to its node (None: left out)."""
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        source = group(module)
        if source is None:
            continue
        targets = graph.setdefault(source, set())
        imported = filter(None, map(module_of, imported_names(path.read_text(), module, path.name == "__init__.py")))
        targets.update(t for t in map(group, imported) if t is not None and t != source)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle as a list of nodes (first repeated at the end), or None."""
    state: dict[str, str] = {}  # "open" while on the current path, "done" once fully explored
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        path.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == "open":
                return [*path[path.index(target) :], target]
            if target not in state and (cycle := visit(target)) is not None:
                return cycle
        state[node] = "done"
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)) is not None:
            return cycle
    return None


def top_level(name: str) -> str | None:
    head = name.split(".")[0]
    return head if head in TOP_LEVEL else None


def model_part(name: str) -> str | None:
    """model.networks.bcssn -> model.networks (a subpackage is one node); model.raster stays itself."""
    parts = name.split(".")
    if parts[0] != "model" or len(parts) < 2:
        return None
    return ".".join(parts[:2])


def part(name: str) -> str | None:
    """A module's node for the directions: model's sub-package or module (``model_part``), else its package."""
    return model_part(name) or top_level(name)


def test_the_cycle_finder_finds_a_cycle_and_accepts_a_dag() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_imports_are_read_inside_functions_and_relative_ones_resolved() -> None:
    source = "import numpy\nfrom . import layers\ndef f():\n    from ..planners.base import Planner\n"
    names = set(imported_names(source, "model.networks.bcssn", is_package=False))
    assert {"numpy", "model.networks.layers", "model.planners.base.Planner"} <= names
    assert set(imported_names("from .x import y", "model.data", is_package=True)) == {"model.data.x.y"}
    assert module_of("model.planners.base.Planner") == "model.planners.base"
    assert module_of("model.networks.layers") == "model.networks.layers" and module_of("numpy") is None


def test_no_two_modules_import_each_other_even_through_others() -> None:
    """File by file: a cycle inside one sub-package (learned -> onnx -> learned) is a cycle too."""
    graph = dependency_graph(lambda name: name)
    assert {"model.planners.learned", "model.networks.onnx_export", "server.recording.writer"} <= set(graph)
    assert find_cycle(graph) is None, f"import cycle between modules: {' -> '.join(find_cycle(graph) or [])}"


def test_model_subpackages_form_no_cycle() -> None:
    graph = dependency_graph(model_part)
    assert {"model.networks", "model.planners", "model.training", "model.data"} <= set(graph)
    assert find_cycle(graph) is None, f"import cycle in model/: {' -> '.join(find_cycle(graph) or [])}"


@pytest.mark.parametrize(
    ("lower", "upper"),
    [
        ("model.networks", "model.planners"),  # planners depend on networks, never the reverse
        ("model.networks", "model.training"),  # a network, its checkpoint and its ONNX export without the trainer
        ("model.training", "model.planners"),
        ("model.planners", "model.training"),  # a planner loads a checkpoint, it does not train
        ("model.data", "model.networks"),
        ("model.data", "model.training"),
        ("model.scene", "model.raster"),
        ("world", "model.training"),  # the world drives planners; DAgger's trainer calls it, not the reverse
    ],
)
def test_dependency_direction(lower: str, upper: str) -> None:
    graph = dependency_graph(part)
    assert upper not in graph.get(lower, set()), f"{lower} imports {upper}"


def test_model_reads_no_environment_but_torchruns() -> None:
    """Library code takes its settings as arguments (e.g. model.planners.runtime.PlannerRuntime); the one
    exception is torchrun's WORLD_SIZE / RANK / LOCAL_RANK, read where the distributed training starts."""
    readers = sorted(
        f"{path.relative_to(ROOT)}:{node.lineno}"
        for path in sorted((ROOT / "model").rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path)))
        if (isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv", "putenv"))
        or (isinstance(node, ast.alias) and node.name in ("environ", "getenv"))
    )
    assert all(reader.startswith("model/training/distributed.py:") for reader in readers), readers


def test_top_level_packages_point_one_way() -> None:
    graph = dependency_graph(top_level)
    assert find_cycle(graph) is None, f"import cycle between packages: {' -> '.join(find_cycle(graph) or [])}"
    assert graph.get("unity_protocol", set()) == set(), "the contract imports nothing of ours"
    assert graph.get("dynamics", set()) <= {"unity_protocol"}
    assert graph.get("calibration", set()) <= {"unity_protocol"}
    assert not graph.get("model", set()) & {"server", "world", "bridge"}
    assert "server" not in graph.get("world", set()), "the world reaches the server only through bridge"


def test_no_cache_is_keyed_by_id() -> None:
    """``id()`` is reused once its object is collected, so no module of ours may key anything by it: a cache
    belongs to the object whose data it holds (e.g. ``Scenario.agent_table``, ``model.scene.MapCache``)."""
    calls = [
        f"{path.relative_to(ROOT)}:{node.lineno}"
        for package in TOP_LEVEL
        for path in sorted((ROOT / package).rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path)))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "id"
    ]
    assert calls == []
