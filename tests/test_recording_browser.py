"""The web viewer in a real browser (headless Chromium, software WebGL): the URL that `replay --web`
prints, and the one a live session's recorder prints, show the recording, not Rerun's welcome page.

The recording's BEV raster is one flat colour (a finished episode's, still there at the end of the
`step` timeline, where the viewer opens a file) found nowhere in the viewer's own interface (cyan); a
screenshot of the recording must hold a good share of it, and one of the bare viewer URL (the welcome
page, what `replay --web` used to print) none. Without Chromium the tests skip, except under CI=true,
where they fail: `make test` installs it (`make browser-toolchain`).
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from child_processes import marked_env, wait_gone
from conftest import under_ci
from headless_chromium import HeadlessChromium, chromium_executable, colour_fraction, save_png
from test_recording import action, observation
from test_recording_viewer import start_replay_web

from bridge.endpoints import free_port
from server.recording import SessionRecorder
from unity_protocol.messages import EpisodeEnd

pytestmark = pytest.mark.browser

CYAN = (0, 255, 255)
SHOWN = 0.01  # the raster view covers ~3 % of a 1280x800 window with the default blueprint
ABSENT = 0.0005
LOAD_TIMEOUT_S = 120.0  # Wasm + WebGL on the CPU of a loaded 2-core machine


@pytest.fixture(scope="module")
def browser() -> Iterator[HeadlessChromium]:
    executable = chromium_executable()
    if executable is None:
        message = "chromium is not installed (make browser-toolchain installs Debian's chromium)"
        if under_ci():
            pytest.fail(message)
        pytest.skip(message)
    with HeadlessChromium(executable) as chromium:
        yield chromium


def cyan_raster() -> np.ndarray:
    raster = np.zeros((224, 224, 5), np.float32)
    raster[..., 3:5] = 1.0  # map G and B: cyan; no agent, no ego
    return raster


def record_steps(recorder: SessionRecorder, steps: int = 12, end: bool = True) -> None:
    """An episode with a cyan raster; ended (as a finished run's are) or still running (a live one)."""
    raster = cyan_raster()
    recorder.log_episode_start("w0", 0, scenario="browser", seed=0, planner="constant_velocity")
    for step in range(steps):
        obs = observation("w0", 0, step)
        recorder.log_step(obs, action(obs), raster)
    if end:
        ended = EpisodeEnd(world_id="w0", episode_id=0, scenario="browser", seed=0, steps=steps, miles=0.01)
        recorder.log_episode_end("w0", ended, "constant_velocity")


def _shows_cyan(image: np.ndarray) -> bool:
    return colour_fraction(image, CYAN) > SHOWN


def test_replay_web_url_shows_the_recording_and_the_bare_url_does_not(
    browser: HeadlessChromium, tmp_path: Path
) -> None:
    path = tmp_path / "cyan.rrd"
    with SessionRecorder(path=path, name="browser-test") as recorder:
        record_steps(recorder)
    env, marker = marked_env()
    web_port = free_port()
    replay, url = start_replay_web(path, env, web_port)
    try:
        shown = browser.screenshot_until(url, _shows_cyan, LOAD_TIMEOUT_S)
        save_png(shown, tmp_path / "replay.png")
        # The control: the viewer's bare address is its welcome page, which the check must tell apart.
        welcome = browser.screenshot_until(f"http://127.0.0.1:{web_port}/", _shows_cyan, 15.0)
        save_png(welcome, tmp_path / "welcome.png")
    finally:
        replay.send_signal(signal.SIGINT)  # Ctrl-C
        replay.wait(timeout=60)
    fractions = colour_fraction(shown, CYAN), colour_fraction(welcome, CYAN)
    assert fractions[0] > SHOWN, f"{url} does not show the recording: {fractions} (see {tmp_path}/replay.png)"
    assert fractions[1] < ABSENT, f"the welcome page holds the raster's colour: {fractions} ({tmp_path})"
    assert wait_gone(marker, "rerun") == []


def test_a_live_sessions_web_viewer_url_shows_the_session(browser: HeadlessChromium, tmp_path: Path) -> None:
    with SessionRecorder(path=tmp_path / "live.rrd", name="browser-live", viewer="web") as recorder:
        assert recorder.viewer_url is not None
        record_steps(recorder, end=False)
        recorder.flush()
        shown = browser.screenshot_until(recorder.viewer_url, _shows_cyan, LOAD_TIMEOUT_S)
        save_png(shown, tmp_path / "live.png")
    fraction = colour_fraction(shown, CYAN)
    assert fraction > SHOWN, f"{recorder.viewer_url}: no recording ({fraction}; see {tmp_path}/live.png)"
