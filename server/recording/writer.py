"""``SessionRecorder``: every step of every world and episode into one ``.rrd`` file, and optionally a live viewer.

Paths and row columns are ``server.recording.paths``; colours and the blueprint ``style``; viewer
processes ``viewer``. Timelines: ``step`` (sequence, the observation's step, restarting every episode)
and ``sim_time`` (duration, seconds of simulation, restarting too); the SDK's own ``log_time`` orders
the whole session. At the end of an episode its ``scene`` and ``raster`` subtrees are cleared on
``log_time`` only, so scrubbing ``log_time`` replays the episodes one after the other; on ``step`` the
episodes overlap (useful to compare them, and what the viewer shows when it opens a file: its end), and
the time series show one line per world and episode.

Threading: one worker thread owns the Rerun stream. Every ``log_*`` call only queues a job and returns
(the server calls them from its planning loop); the worker renders (raster composite, camera JPEG, a
raster the planner did not need), converts and logs, in call order. The queue holds at most
``MAX_PENDING_JOBS``; beyond that a call waits for the worker (back-pressure: nothing is dropped).
A job that fails is logged and counted in ``failed_jobs``; the recorder goes on with the next one.

Infractions: given the episode's map (``log_episode_start(..., road_map=...)``, as the server does for every
world), the worker collects the episode's observations into a trace (``model.evaluation.driving.TraceRecorder``)
and at the episode's end computes its driving terms and its infractions (``model.evaluation.infractions``: the
one metrics module, whatever world sent the observations). Each infraction is a WARN event on ``events/{w}``
and a marker where it peaked (``scene/{w}/{e}/infractions``), both at its first step on ``step`` and
``sim_time``, and a row (``episodes/{w}/{e}/infractions``) that the reader counts; the terms are one row
(``episodes/{w}/{e}/driving``). The trace holds the observations the server planned on: unlike the mock
world's own loop, no observation of where the last action left the ego, so its terms may differ from
``eval``'s by that last step.

Sinks: the file always; ``viewer="spawn"`` also a native viewer, ``viewer="web"`` also a web viewer
child (``viewer.WebViewer``), whose URL goes to stderr (stdout is the server's ready line, which
``demo`` reads) and to ``viewer_url``. The native viewer stays open after ``close``; the web child stops.

Crash safety: the SDK's batcher hands chunks to the file sink every 200 ms, so a killed process loses
at most the last ~0.2 s plus what was still queued; after an episode end, an error, or ``flush()`` the
file holds everything logged before it. A file without its footer (crashed run) reads with
``RrdReader(...).stream()`` and in the viewer; ``rerun rrd migrate FILE`` rewrites it with a footer.
"""

from __future__ import annotations

import datetime
import logging
import queue
import sys
import threading
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import rerun as rr

from calibration.camera import camera_matrix
from model.evaluation.driving import TraceRecorder, driving_terms
from model.evaluation.infractions import Infraction, infractions
from model.raster_rgb import raster_composite
from model.scene import RoadMap
from server.recording import paths, style
from server.recording.paths import EpisodeLeaf, Signal
from server.recording.viewer import VIEWERS, Viewer, WebViewer, ensure_native_viewer, grpc_url
from unity_protocol.messages import (
    RASTER_SHAPE,
    Action,
    CameraFrame,
    CameraIntrinsics,
    CollisionType,
    EpisodeEnd,
    ErrorCode,
    Observation,
    SafetyVerdict,
)

log = logging.getLogger(__name__)

DEFAULT_RUNS_DIR = Path("runs")
PATH_SEGMENT_POINTS = 64
"""Driven-path points per logged strip: re-logging the whole path every step would cost O(n^2) bytes."""
MAX_PENDING_JOBS = 256
"""Calls queued for the worker (about 13 s of one world at 20 Hz); beyond that a call waits."""

Raster = np.ndarray | Callable[[], np.ndarray]
"""A (224, 224, 5) float32 raster in [0, 1], or a function that renders it (called on the worker)."""


def default_recording_path(name: str, runs_dir: Path = DEFAULT_RUNS_DIR) -> Path:
    """``runs/<UTC yyyymmdd-hhmmss>-<name>.rrd``, with ``-2``, ``-3``... if that file exists already."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    path, copy = runs_dir / f"{stamp}-{name}.rrd", 1
    while path.exists():
        copy += 1
        path = runs_dir / f"{stamp}-{name}-{copy}.rrd"
    return path


def _yaw_quaternions(yaw_rad: np.ndarray) -> np.ndarray:
    """(N,) yaw about +z -> (N, 4) quaternions, xyzw."""
    half = 0.5 * np.asarray(yaw_rad, dtype=np.float64)
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


@dataclass
class _EpisodeState:
    """What the worker accumulates for one world's episode."""

    series_named: bool = False
    camera_intrinsics: dict[str, CameraIntrinsics] = field(default_factory=dict)
    force_names: list[str] = field(default_factory=list)
    path_xyz: list[tuple[float, float, float]] = field(default_factory=list)
    path_segment: int = 0
    collisions_xyz: list[tuple[float, float, float]] = field(default_factory=list)
    collision_labels: list[str] = field(default_factory=list)
    last_step: int = 0
    last_sim_time_s: float = 0.0
    road_map: RoadMap | None = None
    trace: TraceRecorder | None = None  # with a map: the episode's observations, for its infractions
    trace_times: list[tuple[int, float]] = field(default_factory=list)  # (step, sim time) of each trace row


class SessionRecorder:
    """Records a server session to ``path`` (always) and to a live viewer (optional).

    Call ``log_step`` once per planned step, ``log_episode_start`` / ``log_episode_end`` around each
    episode, ``log_error`` for refused messages, and ``close`` at the end (or use it as a context
    manager). Any thread may call them; they return once the call is queued.
    """

    def __init__(
        self,
        application_id: str = "bcssn-sim",
        path: Path | str | None = None,
        *,
        name: str = "session",
        viewer: Viewer = "none",
        spawn_port: int = 9876,
        camera_jpeg_quality: int = 85,
    ) -> None:
        """``path`` defaults to ``default_recording_path(name)``; parent directories are created.

        ``viewer``: "none" (file only), "spawn" (a native viewer on 127.0.0.1:``spawn_port``, reused
        if one is already listening there; it stays open after ``close``) or "web" (a web viewer on
        free ports of 127.0.0.1, stopped by ``close``; its URL is printed to stderr and kept in ``viewer_url``).
        """
        if viewer not in VIEWERS:
            raise ValueError(f"viewer must be one of {VIEWERS}, got {viewer!r}")
        self.path = Path(path) if path is not None else default_recording_path(name)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.viewer_url: str | None = None
        self.failed_jobs = 0
        self._camera_jpeg_quality = camera_jpeg_quality
        self._web: WebViewer | None = None
        self._episodes: dict[tuple[str, int], _EpisodeState] = {}
        self._jobs: queue.Queue[Callable[[], None] | None] = queue.Queue(maxsize=MAX_PENDING_JOBS)
        self._close_lock = threading.Lock()
        self._closed = False

        # An explicit id: the SDK's default is one id per process, shared by every recorder in it.
        self._rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
        try:
            self._rec.set_sinks(*self._sinks(viewer, spawn_port), default_blueprint=style.default_blueprint())
        except BaseException:
            self._stop_web()
            raise
        self._rec.send_recording_name(name)
        self._rec.log(paths.SCENE, rr.ViewCoordinates.RIGHT_HAND_Z_UP, style.annotation_context(), static=True)
        self._worker = threading.Thread(target=self._work, name="bcssn-recorder", daemon=True)
        self._worker.start()

    def _sinks(self, viewer: Viewer, spawn_port: int) -> list[rr.FileSink | rr.GrpcSink]:
        sinks: list[rr.FileSink | rr.GrpcSink] = [rr.FileSink(str(self.path))]
        if viewer == "spawn":
            ensure_native_viewer(spawn_port)
            sinks.append(rr.GrpcSink(grpc_url(spawn_port)))
        elif viewer == "web":
            # The sink connects once the proxy listens (WebViewer waits for it): nothing is sent into the void.
            self._web = WebViewer()
            self.viewer_url = self._web.url
            print(f"rerun web viewer: {self.viewer_url}", file=sys.stderr, flush=True)
            sinks.append(rr.GrpcSink(grpc_url(self._web.grpc_port)))
        return sinks

    # ----- the calls: each queues one job -------------------------------------------------------

    def log_episode_start(
        self,
        world_id: str,
        episode_id: int,
        scenario: str,
        seed: int,
        planner: str,
        road_map: RoadMap | None = None,
    ) -> None:
        """An episode begins: its scenario, seed and the planner driving it (step 0, sim time 0). With its
        ``road_map``, the episode's infractions are computed at its end (on the worker) and recorded."""
        self._submit(partial(self._write_episode_start, world_id, episode_id, scenario, seed, planner, road_map))

    def log_episode_end(self, world_id: str, end: EpisodeEnd, planner: str) -> None:
        """An episode ended with the world's own metrics; its scene is cleared and the file flushed."""
        self._submit(partial(self._write_episode_end, world_id, end, planner))

    def log_error(self, world_id: str, code: ErrorCode, message: str) -> None:
        """A message of this world that the server refused (at the world's last step); the file is flushed."""
        self._submit(partial(self._write_error, world_id, code, message))

    def log_step(
        self,
        obs: Observation,
        action: Action,
        raster: Raster | None = None,
        forces: Mapping[str, float] | None = None,
    ) -> None:
        """One closed-loop step: what the world sent, what the planner answered (and its safety verdict).

        ``raster``: (224, 224, 5) float32 in [0, 1], channels [agents, ego, map R, G, B], or a function
        that renders it on the worker (the observation's own raster is used when this is None).
        ``forces``: name -> newtons, e.g. the dynamics' drive, brake, drag, rolling and grade forces.
        Arrays are read on the worker after this returns, without a copy: do not write into them
        afterwards (a fresh array per step, as the rasterizer returns, is fine).
        """
        if isinstance(raster, np.ndarray) and raster.shape != RASTER_SHAPE:
            raise ValueError(f"raster must have shape {RASTER_SHAPE}, got {raster.shape}")
        self._submit(partial(self._write_step, obs, action, raster, None if forces is None else dict(forces)))

    def log_replan(self, obs: Observation, action: Action, ade_m: float | None, verdict: SafetyVerdict) -> None:
        """``replan``'s step: another planner's plan for ``obs`` in the same view as the logged one (``log_step``),
        its displacement from the logged plan as a series, and an event where the safety layer would replace it."""
        self._submit(partial(self._write_replan, obs, action, ade_m, verdict))

    def flush(self) -> None:
        """Block until every call so far is written to the sinks."""
        self._jobs.join()
        self._rec.flush()

    def close(self) -> None:
        """Write what is queued, disconnect (writes the file's footer) and stop the web viewer. Idempotent."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._jobs.put(None)
        self._worker.join()
        self._rec.flush()
        self._rec.disconnect()
        self._stop_web()
        if self.failed_jobs:
            log.warning("recording to %s: %d calls could not be logged", self.path, self.failed_jobs)

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _submit(self, job: Callable[[], None]) -> None:
        if self._closed:
            raise RuntimeError(f"the recorder of {self.path} is closed")
        self._jobs.put(job)

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                job()
            except Exception:
                # One bad step must not end the recording of the session (nor the server); the first
                # failure is logged in full, the count of all of them at close.
                self.failed_jobs += 1
                if self.failed_jobs == 1:
                    log.exception("recording to %s: a call could not be logged", self.path)
            finally:
                self._jobs.task_done()

    def _stop_web(self) -> None:
        if self._web is not None:
            self._web.stop()

    # ----- the worker's side: every Rerun call happens here -------------------------------------

    def _set_time(self, step: int, sim_time_s: float) -> None:
        self._rec.set_time("step", sequence=step)
        self._rec.set_time("sim_time", duration=sim_time_s)

    def _episode(self, row: paths.EpisodeRow) -> _EpisodeState:
        """The episode's state. Its row is written when the episode is first seen, or when ``row`` has more
        than its identity (the start of the episode)."""
        key = (row.world_id, row.episode_id)
        state = self._episodes.get(key)
        if state is None or row.scenario is not None:
            self._rec.log(paths.episode(*key), rr.AnyValues(**row.values()))
        if state is None:
            state = self._episodes[key] = _EpisodeState()
        return state

    def _event(self, world_id: str, text: str, level: rr.TextLogLevel) -> None:
        self._rec.log(paths.events(world_id), rr.TextLog(text, level=level))

    def _write_episode_start(
        self, world_id: str, episode_id: int, scenario: str, seed: int, planner: str, road_map: RoadMap | None
    ) -> None:
        self._set_time(0, 0.0)
        state = self._episode(paths.EpisodeRow(world_id, episode_id, scenario, seed, planner))
        if road_map is not None:
            state.road_map, state.trace, state.trace_times = road_map, TraceRecorder(), []
        self._event(
            world_id,
            f"episode {episode_id} start: scenario {scenario}, seed {seed}, planner {planner}",
            rr.TextLogLevel.INFO,
        )

    def _write_episode_end(self, world_id: str, end: EpisodeEnd, planner: str) -> None:
        state = self._episode(paths.EpisodeRow(world_id, end.episode_id))
        self._set_time(state.last_step + 1, state.last_sim_time_s)
        row = paths.EndRow(episode_end=end.model_dump_json(), planner=planner)
        self._rec.log(paths.episode(world_id, end.episode_id, EpisodeLeaf.END), rr.AnyValues(**row.values()))
        counts = ", ".join(f"{kind.value} {end.collisions.get(kind, 0)}" for kind in CollisionType)
        self._event(
            world_id,
            f"episode {end.episode_id} end: {end.steps} steps, {end.miles:.4f} mi, collisions {counts} ({planner})",
            rr.TextLogLevel.INFO,
        )
        if state.trace is not None and state.road_map is not None and state.trace_times:
            try:
                self._log_infractions(world_id, end.episode_id, state.trace, state.road_map, state.trace_times)
            except Exception:  # the episode's end, clear and flush go on: the failure is counted as a job's
                self.failed_jobs += 1
                log.exception(
                    "recording to %s: the infractions of episode %d could not be logged", self.path, end.episode_id
                )
        # Cleared on log_time alone: scrubbing it plays the episodes one after the other, while on `step` and
        # `sim_time` (where the viewer opens, at the end) every episode's last scene and raster stay in view.
        self._rec.reset_time()
        self._rec.log(paths.scene(world_id, end.episode_id), rr.Clear(recursive=True))
        self._rec.log(paths.raster(world_id, end.episode_id), rr.Clear(recursive=True))
        del self._episodes[(world_id, end.episode_id)]
        self._rec.flush()

    def _log_infractions(
        self,
        world_id: str,
        episode_id: int,
        recorder: TraceRecorder,
        road_map: RoadMap,
        times: list[tuple[int, float]],
    ) -> None:
        """The episode's driving terms (one row, at its end) and each infraction at its first step: an event, a
        marker where it peaked (every infraction so far, as the collisions' markers) and a row."""
        trace = recorder.trace(road_map)
        terms = driving_terms(trace)
        events: list[Infraction] = infractions(trace)
        self._rec.log(
            paths.episode(world_id, episode_id, EpisodeLeaf.DRIVING),
            rr.AnyValues(**paths.DrivingRow(driving_terms=terms.model_dump_json()).values()),
        )
        where: list[tuple[float, float, float]] = []
        labels: list[str] = []
        for index, event in enumerate(events):  # ordered by first step
            first, sim_time_s = times[event.first_step]
            self._set_time(first, sim_time_s)
            steps = {name: times[getattr(event, name)][0] for name in ("first_step", "last_step", "peak_step")}
            shown = event.model_copy(update=steps)  # the observations' own steps
            row = paths.InfractionRow(**{f"infraction_{name}": value for name, value in shown.model_dump().items()})
            self._rec.log(paths.episode(world_id, episode_id, EpisodeLeaf.INFRACTIONS), rr.AnyValues(**row.values()))
            self._event(world_id, f"episode {episode_id} {shown.describe()}", rr.TextLogLevel.WARN)
            where.append((event.x_m, event.y_m, style.EGO_HEIGHT_M + 0.4))
            labels.append(f"{event.kind} {event.amount:.2f} {event.unit}")
            if index + 1 == len(events) or events[index + 1].first_step != event.first_step:
                self._rec.log(
                    paths.scene(world_id, episode_id, "infractions"),
                    rr.Points3D(where, radii=0.5, labels=labels, class_ids=style.INFRACTION_CLASS_ID),
                )

    def _write_error(self, world_id: str, code: ErrorCode, message: str) -> None:
        last = [s for (w, _), s in self._episodes.items() if w == world_id]
        self._set_time(last[-1].last_step if last else 0, last[-1].last_sim_time_s if last else 0.0)
        row = paths.ErrorRow(error_code=code.value, error_message=message)
        self._rec.log(paths.errors(world_id), rr.AnyValues(**row.values()))
        self._event(world_id, f"error {code.value}: {message}", rr.TextLogLevel.ERROR)
        self._rec.flush()

    def _write_step(
        self, obs: Observation, action: Action, raster: Raster | None, forces: dict[str, float] | None
    ) -> None:
        state = self._episode(paths.EpisodeRow(obs.world_id, obs.episode_id))
        state.last_step, state.last_sim_time_s = obs.step, obs.sim_time_s
        if state.trace is not None:
            state.trace.add(obs)
            state.trace_times.append((obs.step, obs.sim_time_s))
        self._set_time(obs.step, obs.sim_time_s)
        self._log_boxes(obs)
        self._log_plan_and_path(obs, action, state)
        if obs.collisions:
            self._log_collisions(obs, state)
        self._log_signals(obs, action, forces, state)
        if action.safety is not None:
            self._log_safety(obs, action)
        image = raster() if callable(raster) else raster if raster is not None else obs.raster
        if image is not None:
            if image.shape != RASTER_SHAPE:
                raise ValueError(f"raster must have shape {RASTER_SHAPE}, got {image.shape}")
            self._rec.log(paths.raster(obs.world_id, obs.episode_id), rr.Image(raster_composite(image)))
        if obs.camera is not None:
            self._log_camera(obs, obs.camera, state)

    def _write_replan(self, obs: Observation, action: Action, ade_m: float | None, verdict: SafetyVerdict) -> None:
        state = self._episode(paths.EpisodeRow(obs.world_id, obs.episode_id))
        state.last_step, state.last_sim_time_s = obs.step, obs.sim_time_s
        self._set_time(obs.step, obs.sim_time_s)
        plan = [(w.x_m, w.y_m, 0.08) for w in action.trajectory_world]
        self._rec.log(
            paths.scene(obs.world_id, obs.episode_id, "replan"),
            rr.LineStrips3D([plan], class_ids=[style.REPLAN_CLASS_ID]),
        )
        if ade_m is not None:
            self._rec.log(paths.signal(Signal.REPLAN_ADE, obs.world_id, obs.episode_id), rr.Scalars(ade_m))
        if verdict.action == "replaced":
            self._event(
                obs.world_id,
                f"episode {obs.episode_id} step {obs.step}: the safety layer would replace the re-planned plan "
                f"({verdict.reason})",
                rr.TextLogLevel.WARN,
            )

    def _log_boxes(self, obs: Observation) -> None:
        ego = obs.ego
        self._rec.log(
            paths.scene(obs.world_id, obs.episode_id, "ego"),
            rr.Boxes3D(
                centers=[(ego.x_m, ego.y_m, ego.z_m + style.EGO_HEIGHT_M / 2)],
                half_sizes=[(ego.length_m / 2, ego.width_m / 2, style.EGO_HEIGHT_M / 2)],
                quaternions=_yaw_quaternions(np.array([ego.yaw_rad])),
                class_ids=[style.EGO_CLASS_ID],
            ),
        )
        agents = obs.agents
        half_heights = np.array([style.AGENT_HEIGHT_M[a.label] / 2 for a in agents])
        xy = np.array([(a.x_m, a.y_m) for a in agents]).reshape(-1, 2)
        half_extents = np.array([(a.length_m / 2, a.width_m / 2) for a in agents]).reshape(-1, 2)
        self._rec.log(
            paths.scene(obs.world_id, obs.episode_id, "agents"),
            rr.Boxes3D(
                centers=np.column_stack([xy, half_heights]),
                half_sizes=np.column_stack([half_extents, half_heights]),
                quaternions=_yaw_quaternions(np.array([a.yaw_rad for a in agents])).reshape(-1, 4),
                class_ids=[style.AGENT_CLASS_IDS[a.label] for a in agents],
                labels=[str(a.track_id) for a in agents],
                show_labels=False,
            ),
        )

    def _log_plan_and_path(self, obs: Observation, action: Action, state: _EpisodeState) -> None:
        plan = [(w.x_m, w.y_m, 0.05) for w in action.trajectory_world]
        self._rec.log(
            paths.scene(obs.world_id, obs.episode_id, "plan"), rr.LineStrips3D([plan], class_ids=[style.PLAN_CLASS_ID])
        )
        state.path_xyz.append((obs.ego.x_m, obs.ego.y_m, 0.02))
        if len(state.path_xyz) > PATH_SEGMENT_POINTS:
            # Start a new strip that shares its first point with the end of the previous one.
            state.path_xyz = state.path_xyz[-2:]
            state.path_segment += 1
        if len(state.path_xyz) >= 2:
            self._rec.log(
                paths.scene(obs.world_id, obs.episode_id, "path", str(state.path_segment)),
                rr.LineStrips3D([state.path_xyz], class_ids=[style.PATH_CLASS_ID]),
            )

    def _log_collisions(self, obs: Observation, state: _EpisodeState) -> None:
        row = paths.CollisionRow(
            track_id=[c.track_id for c in obs.collisions],
            collision_type=[c.type.value for c in obs.collisions],
            collision_sim_time_s=[c.sim_time_s for c in obs.collisions],
        )
        self._rec.log(paths.episode(obs.world_id, obs.episode_id, EpisodeLeaf.COLLISIONS), rr.AnyValues(**row.values()))
        for event in obs.collisions:
            state.collisions_xyz.append((obs.ego.x_m, obs.ego.y_m, style.EGO_HEIGHT_M))
            state.collision_labels.append(f"{event.type.value} #{event.track_id}")
            self._event(
                obs.world_id,
                f"episode {obs.episode_id} step {obs.step}: {event.type.value} collision with track {event.track_id}",
                rr.TextLogLevel.WARN,
            )
        self._rec.log(
            paths.scene(obs.world_id, obs.episode_id, "collisions"),
            rr.Points3D(
                state.collisions_xyz, radii=0.6, labels=state.collision_labels, class_ids=style.COLLISION_CLASS_ID
            ),
        )

    def _log_safety(self, obs: Observation, action: Action) -> None:
        """The safety layer's verdict: a row every step it ran, the time to collision as a series, an event
        when it replaced the plan."""
        verdict = action.safety
        assert verdict is not None
        row = paths.SafetyRow(safety_action=verdict.action, safety_reason=verdict.reason, safety_ttc_s=verdict.ttc_s)
        self._rec.log(paths.episode(obs.world_id, obs.episode_id, EpisodeLeaf.SAFETY), rr.AnyValues(**row.values()))
        if verdict.ttc_s is not None:
            self._rec.log(paths.signal(Signal.SAFETY_TTC, obs.world_id, obs.episode_id), rr.Scalars(verdict.ttc_s))
        if verdict.action == "replaced":
            ttc = "" if verdict.ttc_s is None else f", time to collision {verdict.ttc_s:.2f} s"
            self._event(
                obs.world_id,
                f"episode {obs.episode_id} step {obs.step}: the safety layer replaced the plan ({verdict.reason}{ttc})",
                rr.TextLogLevel.WARN,
            )

    def _log_signals(
        self, obs: Observation, action: Action, forces: dict[str, float] | None, state: _EpisodeState
    ) -> None:
        controls = action.controls

        def series(kind: Signal, archetype: rr.Scalars | rr.SeriesLines, static: bool = False) -> None:
            self._rec.log(paths.signal(kind, obs.world_id, obs.episode_id), archetype, static=static)

        series(Signal.SPEED, rr.Scalars(float(np.hypot(obs.ego.vx_mps, obs.ego.vy_mps))))
        series(Signal.STEERING, rr.Scalars(controls.steering_rad))
        series(Signal.LATENCY, rr.Scalars(action.planner_latency_ms))
        if not state.series_named:
            state.series_named = True
            series(Signal.CONTROLS, rr.SeriesLines(names=["drive", "brake"]), static=True)
        series(Signal.CONTROLS, rr.Scalars([controls.drive_force_n, controls.brake_force_n]))
        if forces:
            new_names = [name for name in forces if name not in state.force_names]
            if new_names:
                state.force_names += new_names
                series(Signal.FORCES, rr.SeriesLines(names=state.force_names), static=True)
            # One entity, one series per name in order of first appearance; a missing force is a gap.
            series(Signal.FORCES, rr.Scalars([float(forces.get(name, np.nan)) for name in state.force_names]))

    def _log_camera(self, obs: Observation, camera: CameraFrame, state: _EpisodeState) -> None:
        base = paths.scene(obs.world_id, obs.episode_id, "camera", paths.part(camera.camera_id))
        k = camera.intrinsics
        self._rec.log(base, rr.Transform3D(translation=camera.pose.translation_m, mat3x3=camera.pose.rotation))
        # Intrinsics rarely change: logged when they do (the viewer keeps the latest for later steps).
        if state.camera_intrinsics.get(camera.camera_id) != k:
            state.camera_intrinsics[camera.camera_id] = k
            self._rec.log(
                f"{base}/image",
                rr.Pinhole(
                    image_from_camera=camera_matrix(k),
                    resolution=[k.width_px, k.height_px],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=2.0,
                ),
            )
        if camera.detections:
            self._rec.log(
                f"{base}/image/detections",
                rr.Points2D(
                    [(d.u_px, d.v_px) for d in camera.detections],
                    radii=4.0,
                    class_ids=[style.AGENT_CLASS_IDS[d.label] for d in camera.detections],
                    labels=[str(d.track_id) for d in camera.detections],
                    show_labels=False,
                ),
            )
        if camera.image is not None:
            image = rr.Image(camera.image, color_model="RGB").compress(jpeg_quality=self._camera_jpeg_quality)
            self._rec.log(f"{base}/image", image)
