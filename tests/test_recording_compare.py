"""`replay --compare A.rrd B.rrd`: two runs of an episode in one viewer, side by side and time-aligned.

The combined file holds both recordings under /a and /b with their step timelines unchanged; in headless Chromium
(as tests/test_recording_browser.py) the web viewer of `replay --compare ... --web` shows both runs' rasters at
once: A's cyan and B's magenta, each a colour the viewer's own interface does not use."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from child_processes import marked_env, read_line_containing, wait_gone
from headless_chromium import HeadlessChromium, colour_fraction, save_png
from test_recording import action, observation
from test_recording_browser import browser as browser  # the module's Chromium, or a skip without it

from bcssn_sim.run.processes import cli_command
from bridge.endpoints import free_port
from server.recording import SessionRecorder, compare_recordings
from unity_protocol.messages import EpisodeEnd

CYAN, MAGENTA = (0, 255, 255), (255, 0, 255)
SHOWN = 0.004  # each of the two raster views covers about 1 % of a 1280x800 window
LOAD_TIMEOUT_S = 120.0


def recording(path: Path, channels: tuple[int, ...], steps: int = 12) -> Path:
    raster = np.zeros((224, 224, 5), np.float32)
    raster[..., list(channels)] = 1.0
    with SessionRecorder(path=path, name=path.stem) as recorder:
        recorder.log_episode_start("w0", 0, scenario="compare", seed=0, planner=path.stem)
        for step in range(steps):
            obs = observation("w0", 0, step)
            recorder.log_step(obs, action(obs), raster)
        end = EpisodeEnd(world_id="w0", episode_id=0, scenario="compare", seed=0, steps=steps, miles=0.01)
        recorder.log_episode_end("w0", end, path.stem)
    return path


@pytest.fixture
def two_runs(tmp_path: Path) -> tuple[Path, Path]:
    return recording(tmp_path / "cyan.rrd", (3, 4)), recording(tmp_path / "magenta.rrd", (2, 4))


def test_the_combined_recording_holds_both_runs_on_the_same_steps(two_runs: tuple[Path, Path], tmp_path: Path):
    from rerun.chunk import RrdReader

    out = compare_recordings(*two_runs, tmp_path / "both.rrd")
    steps: dict[str, set[int]] = {"a": set(), "b": set()}
    for chunk in RrdReader(out).stream().to_chunks():
        side = chunk.entity_path.split("/")[1]
        if chunk.entity_path.endswith("/ep0/plan"):
            steps[side] |= set(chunk.to_record_batch().column("step").to_pylist())
    assert steps["a"] == steps["b"] == set(range(12))


@pytest.mark.browser
def test_replay_compare_shows_both_runs_side_by_side(
    browser: HeadlessChromium, two_runs: tuple[Path, Path], tmp_path: Path
) -> None:
    env, marker = marked_env()
    command = cli_command("replay", "--compare", *map(str, two_runs), "--web", "--web-port", str(free_port()))
    replay = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = read_line_containing(replay, "http://", 60.0)
        url = line[line.index("http://") :].split()[0]

        def both(image: np.ndarray) -> bool:
            return colour_fraction(image, CYAN) > SHOWN and colour_fraction(image, MAGENTA) > SHOWN

        shown = browser.screenshot_until(url, both, LOAD_TIMEOUT_S)
        save_png(shown, tmp_path / "compare.png")
    finally:
        replay.send_signal(signal.SIGINT)
        replay.wait(timeout=60)
    fractions = colour_fraction(shown, CYAN), colour_fraction(shown, MAGENTA)
    assert min(fractions) > SHOWN, f"{url}: not both runs: {fractions} (see {tmp_path}/compare.png)"
    assert wait_gone(marker, "rerun") == []
