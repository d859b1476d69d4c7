"""``RunConfig``: everything that defines one closed-loop run of ``demo`` or ``eval`` — its episodes, its worlds,
and the settings it hands its server (explicitly, as a file: ``serve --settings``)."""

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, FilePath, model_validator

from bridge.endpoints import check_endpoint
from model.planners.runtime import PlannerRuntime
from server.settings import Endpoint, ServerSettings

MAX_WORLDS = 256  # each world is a Zenoh client of the run's one server


class RunConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    episodes: int | None = Field(None, ge=1, description="run episodes 0 .. N-1 of the suite (see miles)")
    miles: float | None = Field(
        None,
        gt=0,
        allow_inf_nan=False,
        description="instead of episodes: run episodes in id order until the finished ones 0 .. K-1 cover at "
        "least M miles (K does not depend on worlds)",
        json_schema_extra={"metavar": "M"},
    )
    worlds: int | None = Field(
        None,
        ge=1,
        le=MAX_WORLDS,
        description="concurrent worlds, each with its own world id (default 2 per core, at most 64; 1 with "
        "record_zarr)",
        json_schema_extra={"metavar": "N"},
    )
    world_processes: int | None = Field(
        None,
        ge=1,
        description="spread the worlds over P `bcssn-sim world` processes (default one per two cores; at most one "
        "per world)",
        json_schema_extra={"metavar": "P"},
    )
    seed: int = Field(0, ge=0, description="episode i uses seed SEED+i")
    scenario: str = Field("all", description="one scenario of the suite, or all (cycled)")
    scenario_file: list[FilePath] = Field(
        default_factory=list,
        description="a scenario file (repeatable, docs/scenarios.md): the run's suite is --suite's scenarios, then "
        "these files, instead of the built-ins; --scenario NAME runs one of them (or a built-in)",
        json_schema_extra={"metavar": "FILE"},
    )
    suite: FilePath | None = Field(
        None,
        description="a suite file: scenario files or names, each with a weight (episodes per cycle), as the run's "
        "suite",
        json_schema_extra={"metavar": "FILE"},
    )
    ego_model: Literal["kinematic", "dynamic"] = Field(
        "dynamic",
        description="how the mock world moves the ego: kinematic follows the planned trajectory, dynamic applies "
        "the action's controls as forces",
    )
    perception: Literal["privileged", "camera"] = Field(
        "privileged", description="camera: the world also sends a front camera's pixel detections"
    )
    label: str | None = Field(None, description="row name of this result in `bcssn-sim report`")
    json_path: Path | None = Field(None, description="write the result (an EvalResult) here")
    resume: FilePath | None = Field(
        None,
        description="go on from an earlier result of the same planner, checkpoint, scenario, seed, ego model and "
        "perception: its finished episodes 0 .. K-1 are kept, the rest are run, the result is rewritten there",
        json_schema_extra={"metavar": "RESULT.json"},
    )
    record_zarr: Path | None = Field(
        None,
        description="the world records its episodes as l5kit zarr here, perturbing the ego (training data: use "
        "the expert planner)",
    )
    listen: Endpoint | None = Field(None, description="the server's endpoint (default: a free port on 127.0.0.1)")
    zenoh_config: FilePath | None = Field(
        None, description="a Zenoh JSON5 config (TLS, user/password, ACL) for the server and every world"
    )
    replay: Path | None = Field(
        None,
        description="l5kit's closed-loop protocol instead of the suite: replay the logged scenes of DATA (a zarr "
        "or dataset directory) with the planner driving the ego",
        json_schema_extra={"metavar": "DATA"},
    )
    scenes: str = Field(":", description="with replay: the scenes to replay, A:B", json_schema_extra={"metavar": "A:B"})
    from_log: Path | None = Field(
        None,
        description="re-drive the episodes of a wire log (serve --record-wire) from their logged start with this "
        "run's planner: the mock world where the log names a scenario of the suite and a seed, else the log-replay "
        "world with the logged agents (non-reactive)",
        json_schema_extra={"metavar": "LOG"},
    )
    server: ServerSettings = Field(default_factory=ServerSettings)
    runtime: PlannerRuntime = Field(default_factory=PlannerRuntime)

    @model_validator(mode="after")
    def _one_target(self) -> "RunConfig":
        if self.episodes is not None and self.miles is not None:
            raise ValueError("give --episodes or --miles, not both")
        if self.record_zarr is not None and self.worlds not in (None, 1):
            raise ValueError("--record-zarr writes one zarr from one world: use --worlds 1")
        if (self.scenario_file or self.suite) and (self.resume or self.replay or self.from_log):
            raise ValueError(
                "--scenario-file and --suite run scenario files: not with --replay or --from-log, and not with "
                "--resume (a result does not record the files it ran)"
            )
        if self.resume is not None and self.json_path not in (None, self.resume):
            raise ValueError("--resume writes the result it goes on from: leave out --json, or give it the same path")
        return self

    @property
    def result_path(self) -> Path | None:
        return self.json_path or self.resume

    @property
    def world_count(self) -> int:
        return self.worlds or (1 if self.record_zarr is not None else default_worlds())

    @property
    def process_count(self) -> int:
        return min(self.world_count, self.world_processes or default_world_processes(self.world_count))

    def slots(self) -> list[int]:
        """Worlds per process, as even as possible."""
        base, extra = divmod(self.world_count, self.process_count)
        return [base + (k < extra) for k in range(self.process_count)]

    def server_settings(self, endpoint: str, reference_planner: str | None) -> ServerSettings:
        """What the run's server is given: this run's planner and recording on ``endpoint``."""
        return self.server.model_copy(
            update={
                "listen": [check_endpoint(endpoint)],
                "zenoh_config": self.zenoh_config,
                "reference_planner": reference_planner,
            }
        )

    def server_runtime(self) -> PlannerRuntime:
        """The run's planner runtime, its threads defaulting to the cores the world processes leave."""
        threads = self.runtime.threads or default_planner_threads(self.process_count)
        return self.runtime.model_copy(update={"threads": threads})


def default_worlds(cpus: int | None = None) -> int:
    """Two per core: a lockstep world waits while the server plans, so one per core leaves cores idle, and on
    the 2-core machine 4 worlds in one process stepped faster than 1 or 16 (bench/bench_eval.py)."""
    return min(64, 2 * (cpus or os.cpu_count() or 1))


def default_world_processes(worlds: int, cpus: int | None = None) -> int:
    """One process per two cores (threads of one process share its interpreter lock), at most one per world."""
    return max(1, min(worlds, (cpus or os.cpu_count() or 1) // 2))


def default_planner_threads(world_processes: int, cpus: int | None = None) -> int:
    """The cores the world processes leave (torch's default of all cores fights them and Zenoh's threads)."""
    return max(1, (cpus or os.cpu_count() or 1) - world_processes)
