"""Session recording with Rerun: the one package of the project that calls the Rerun SDK.

    paths.py    the entity paths and the columns of the rows read back: one definition for writer and reader
    style.py    class ids, colours, box heights, the default blueprint
    writer.py   SessionRecorder: one worker thread logs every step to the .rrd file (and a live viewer)
    reader.py   summarize_recording: a file back into a RecordingSummary (episodes, collisions, safety)
    viewer.py   the `rerun` viewer processes on 127.0.0.1 (native, web), their URLs and their cleanup
    compare.py  two recordings as one, side by side and time-aligned (``replay --compare``)

The BEV raster's picture (``raster_composite``) is the rasterizer's, in ``model.raster_rgb``.
Importing the package is cheap: the names below load their module (and the Rerun SDK) on first use,
so that ``viewer.VIEWERS`` serves the command line's ``--help`` without the SDK.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the same names, for type checkers (re-exports)
    from server.recording.compare import compare_recordings as compare_recordings
    from server.recording.reader import EpisodeSummary as EpisodeSummary
    from server.recording.reader import RecordingReadError as RecordingReadError
    from server.recording.reader import RecordingSummary as RecordingSummary
    from server.recording.reader import SafetySummary as SafetySummary
    from server.recording.reader import format_summary as format_summary
    from server.recording.reader import summarize_recording as summarize_recording
    from server.recording.viewer import VIEWERS as VIEWERS
    from server.recording.viewer import Viewer as Viewer
    from server.recording.viewer import ViewerError as ViewerError
    from server.recording.viewer import open_viewer as open_viewer
    from server.recording.viewer import rerun_binary as rerun_binary
    from server.recording.writer import SessionRecorder as SessionRecorder
    from server.recording.writer import default_recording_path as default_recording_path

_HOME = {
    "compare_recordings": "compare",
    "EpisodeSummary": "reader",
    "RecordingReadError": "reader",
    "RecordingSummary": "reader",
    "SafetySummary": "reader",
    "format_summary": "reader",
    "summarize_recording": "reader",
    "VIEWERS": "viewer",
    "Viewer": "viewer",
    "ViewerError": "viewer",
    "open_viewer": "viewer",
    "rerun_binary": "viewer",
    "SessionRecorder": "writer",
    "default_recording_path": "writer",
}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)
