"""Two recordings of the same episode side by side in one viewer (``replay --compare A.rrd B.rrd``).

Both files' chunks go into one new recording, under ``/a/...`` and ``/b/...`` (every entity path prefixed, its
timelines untouched), with a blueprint that puts A's world view and raster beside B's and draws both runs'
speed, controls and planner latency in shared time series. Time-aligned by construction: a recording's ``step``
and ``sim_time`` timelines count from each episode's start, so step k of A is beside step k of B (the time
panel opens on ``step``); ``log_time`` (wall clock) is kept but means nothing across the two.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from server.recording import paths
from server.recording.paths import Signal

SIDES = ("a", "b")
SHARED_SERIES = {
    Signal.SPEED: "Speed (m/s): A and B",
    Signal.CONTROLS: "Commanded forces (N): A and B",
    Signal.STEERING: "Steering (rad): A and B",
    Signal.LATENCY: "Planner latency (ms): A and B",
}


def comparison_blueprint(names: tuple[str, str]) -> rrb.Blueprint:
    """A's world and raster, B's world and raster, and the shared time series, on the ``step`` timeline."""

    def side(label: str, name: str) -> rrb.Vertical:
        return rrb.Vertical(
            rrb.Spatial3DView(name=f"{label.upper()}: {name}", origin=f"/{label}/{paths.SCENE}"),
            rrb.Spatial2DView(name=f"{label.upper()}: BEV raster", origin=f"/{label}/{paths.RASTER}"),
            row_shares=[3, 2],
        )

    series = rrb.Tabs(
        *(
            rrb.TimeSeriesView(
                name=title, origin="/", contents=[f"+ /{s}{paths.signal_origin(signal)}/**" for s in SIDES]
            )
            for signal, title in SHARED_SERIES.items()
        )
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(side(SIDES[0], names[0]), side(SIDES[1], names[1])),
            series,
            row_shares=[3, 1],
        ),
        rrb.TimePanel(timeline="step"),
    )


def compare_recordings(a: Path, b: Path, out: Path) -> Path:
    """Write ``out``: ``a`` and ``b`` as one recording under ``/a`` and ``/b`` with the comparison blueprint."""
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("bcssn-sim", recording_id=uuid.uuid4())
    rec.set_sinks(rr.FileSink(str(out)), default_blueprint=comparison_blueprint((a.name, b.name)))
    rec.send_recording_name(f"{a.name} vs {b.name}")
    for label, path in zip(SIDES, (a, b), strict=True):
        chunks = [c for c in RrdReader(path).stream().to_chunks() if not c.entity_path.startswith("/__")]
        rec.send_chunks([c.with_entity_path(f"/{label}{c.entity_path}") for c in chunks])
    rec.flush()
    rec.disconnect()
    return out
