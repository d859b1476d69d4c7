"""The scenario catalogue: name -> scenario file -> (seed) -> Scenario (typed data, no behaviour).

Every scenario is a file (``world.scenario_format``): the five built-ins ship in ``world/scenario_files`` and
their suite order in its ``suite.yaml``; a run adds files (``--scenario-file``, ``--suite``) and installed
packages add theirs (entry points, ``world.scenario_loading``). An episode is a pure function of (file, seed):
its numbers are drawn from ``numpy.random.default_rng(seed)`` (``world.scenario_sampling``). Events that must
meet the ego (a cut-in, a car running its stop line) are placed from the ego's initial speed, which every planner
starts with, so each planner meets the same situation.

A process has one active catalogue (``use_catalogue``; the built-ins until a run installs its own), which
``make_scenario``, ``episode_spec`` and ``suite_schedule`` read: a world process builds it from the same
arguments as the run that started it, so a file's scenario is known there by its name.
"""

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

from model.polyline import Path as Polyline
from unity_protocol.messages import Environment
from world.scenario_format import ScenarioFile
from world.scenario_loading import ScenarioFileError, installed_scenario_files, load_scenario, load_suite
from world.scenario_sampling import SampledEpisode, column_path, sample, town
from world.traffic import AgentSpec, AgentTable

BUILTIN_DIR = Path(__file__).parent / "scenario_files"
BUILTIN_SUITE = BUILTIN_DIR / "suite.yaml"
BUILTIN_SOURCE = "built-in"
ALL = "all"  # every scenario of the run's suite, cycled

__all__ = ["Scenario", "make_scenario", "episode_spec", "suite_schedule", "town", "SCENARIOS", "Catalogue"]


@dataclass(frozen=True)
class Scenario:
    """The ego starts at arc length ``ego_s0_m`` on its route's path at ``ego_speed0_mps``, heading along it."""

    name: str
    seed: int
    duration_s: float
    route: tuple[str, ...]  # lane ids
    ego_path: Polyline
    ego_s0_m: float
    ego_speed0_mps: float
    agents: tuple[AgentSpec, ...]
    environment: Environment
    # The agents as traffic's arrays, built with the scenario and kept as long as it. Not a cached_property:
    # Python 3.11's holds one lock for every instance, on which the worlds of a process queued (64-world profile).
    agent_table: AgentTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "agent_table", AgentTable.of(self.agents))


def to_scenario(episode: SampledEpisode) -> Scenario:
    """The world's Scenario of a sampled episode: the columns' paths, the agents' specs."""
    return Scenario(
        name=episode.name,
        seed=episode.seed,
        duration_s=episode.duration_s,
        route=episode.route,
        ego_path=column_path(episode.ego_column),
        ego_s0_m=episode.ego_s0_m,
        ego_speed0_mps=episode.ego_speed0_mps,
        agents=tuple(
            AgentSpec(
                track_id=agent.track_id,
                path=column_path(agent.column),
                s0_m=agent.s0_m,
                speed0_mps=agent.speed0_mps,
                driver=agent.driver,
                length_m=agent.length_m,
                width_m=agent.width_m,
                hard_brake=agent.hard_brake,
                lane_change=agent.lane_change,
            )
            for agent in episode.agents
        ),
        environment=episode.environment,
    )


@dataclass(frozen=True)
class Entry:
    scenario: ScenarioFile
    source: str  # "built-in", the file's path, or "entry point NAME of DISTRIBUTION"
    path: Path | None = None


@dataclass(frozen=True)
class Catalogue:
    """The scenarios a process knows by name, and its suite: one cycle of ``all`` (each name weight times)."""

    entries: Mapping[str, Entry]
    suite: tuple[str, ...]

    def entry(self, name: str) -> Entry:
        found = self.entries.get(name) or _installed().get(name)
        if found is None:
            known = ", ".join([*self.entries, *(n for n in _installed() if n not in self.entries)])
            raise ValueError(f"unknown scenario {name!r}; known: {known} (or {ALL})")
        return found

    def make(self, name: str, seed: int) -> Scenario:
        return to_scenario(sample(self.entry(name).scenario, seed))

    def episode_spec(self, scenario: str, seed: int, episode_id: int) -> tuple[str, int]:
        names = self.suite if scenario == ALL else (self.entry(scenario).scenario.name,)
        return names[episode_id % len(names)], seed + episode_id


def _add(entries: dict[str, Entry], entry: Entry) -> None:
    name = entry.scenario.name
    if name == ALL:
        raise ValueError(f"{entry.source}: a scenario may not be named {ALL!r} (it means the whole suite)")
    earlier = entries.get(name)
    if earlier is not None and not (earlier.path is not None and earlier.path == entry.path):
        raise ValueError(f"scenario {name!r} of {entry.source} is also {earlier.source}'s: rename one")
    entries[name] = entry


def _file_entry(path: Path) -> Entry:
    return Entry(load_scenario(path), str(path), path.resolve())


def _suite_names(path: Path, entries: dict[str, Entry]) -> list[str]:
    """A suite file's names, each as often as its weight; its files join ``entries``."""
    names = []
    for item in load_suite(path).scenarios:
        if item.file is not None:
            entry = _file_entry(path.parent / item.file)
            _add(entries, entry)
            name = entry.scenario.name
        else:
            assert item.name is not None  # the model has one of the two
            name = Catalogue(entries, ()).entry(item.name).scenario.name
        names += [name] * item.weight
    return names


@lru_cache(maxsize=1)
def builtin_catalogue() -> Catalogue:
    entries: dict[str, Entry] = {}
    suite = tuple(_suite_names(BUILTIN_SUITE, entries))
    return Catalogue(
        MappingProxyType({n: Entry(e.scenario, BUILTIN_SOURCE, e.path) for n, e in entries.items()}), suite
    )


def run_catalogue(scenario_files: Sequence[Path] = (), suite: Path | None = None) -> Catalogue:
    """The built-ins with a run's files; its suite is the suite file's (then each file once), or the built-ins'
    when neither is given. Raises ScenarioFileError or ValueError naming the file."""
    builtin = builtin_catalogue()
    if not scenario_files and suite is None:
        return builtin
    entries = dict(builtin.entries)
    names = [] if suite is None else _suite_names(suite, entries)
    for path in scenario_files:
        entry = _file_entry(path)
        _add(entries, entry)
        names.append(entry.scenario.name)
    return Catalogue(MappingProxyType(entries), tuple(names))


@lru_cache(maxsize=1)
def _installed() -> Mapping[str, Entry]:
    """Installed packages' scenarios by name, loaded on the first name no run's file gives (a broken file is
    skipped here; ``bcssn-sim scenarios`` shows its error)."""
    entries: dict[str, Entry] = {}
    for item in installed_scenario_files():
        if item.path is None:
            continue
        try:
            entries.setdefault((entry := Entry(load_scenario(item.path), item.source, item.path)).scenario.name, entry)
        except ScenarioFileError:
            continue
    return MappingProxyType(entries)


_active: list[Catalogue] = []


def use_catalogue(catalogue: Catalogue) -> None:
    """Make ``catalogue`` the process's (a world process: the one its run's arguments build)."""
    _active[:] = [catalogue]


def active_catalogue() -> Catalogue:
    return _active[0] if _active else builtin_catalogue()


class _BuiltinScenarios(Mapping[str, ScenarioFile]):
    """The built-ins by name, in suite order, read from their files on first use (not on import)."""

    def __getitem__(self, name: str) -> ScenarioFile:
        return builtin_catalogue().entries[name].scenario

    def __iter__(self) -> Iterator[str]:
        return iter(builtin_catalogue().entries)

    def __len__(self) -> int:
        return len(builtin_catalogue().entries)


SCENARIOS: Mapping[str, ScenarioFile] = _BuiltinScenarios()


def make_scenario(name: str, seed: int) -> Scenario:
    return active_catalogue().make(name, seed)


def episode_spec(scenario: str, seed: int, episode_id: int) -> tuple[str, int]:
    """(scenario, seed) of episode ``episode_id`` of a run, from the id alone: ``all`` cycles through the suite;
    episode i uses seed + i."""
    return active_catalogue().episode_spec(scenario, seed, episode_id)


def suite_schedule(scenario: str, episodes: int, seed: int) -> list[tuple[str, int]]:
    """(scenario, seed) of episodes 0 .. episodes - 1."""
    return [episode_spec(scenario, seed, i) for i in range(episodes)]
