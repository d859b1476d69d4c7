"""The last observed scenes of one world, for planners that read the past (rasters with history, the vectorized
network's agent histories).

One ``HistoryBuffer`` per world (``server.worlds.WorldState.history``): a new one with each episode's map and
on every hello, so no frame of another episode, or of the world's previous session, is ever given as history.
The pipeline calls ``observe`` with each step's scene (ego and agents with their track ids, as the planner
sees them) and gets back the frames ``s, 2 s, .., k s`` steps of ``HISTORY_FRAME_S`` back, newest first, the
past of l5kit's 10 Hz frames whatever the world's own step rate:

- frame j is the observed scene whose ``sim_time_s`` is nearest to ``now - j s HISTORY_FRAME_S``, when one is
  within half a frame of it; else it is None (not observed): before the episode's first step (l5kit's rule at
  a scene's start: the frames before it do not exist, their raster channels are empty, their availability 0),
  or where the world skipped steps;
- an agent is in a past frame only if it was observed then (its track id in that scene), as in l5kit;
- a scene whose time is not after the last one's replaces the frames from its time on (a world that stepped
  back, e.g. a replay restarted without a new map).

Memory is bounded: frames older than the longest history asked for are dropped, and at most
``MAX_FRAMES_KEPT`` are held whatever the world's step rate.
"""

import bisect
from collections import deque

from model.scene import SceneFrame

HISTORY_FRAME_S = 0.1  # l5kit's frame period: one history step
MAX_FRAMES_KEPT = 256  # a world stepping at 100 Hz still has 2.5 s of history


class HistoryBuffer:
    """The scenes a world was observed in, oldest first, for ``observe``'s look-ups."""

    def __init__(self) -> None:
        self._frames: deque[SceneFrame] = deque(maxlen=MAX_FRAMES_KEPT)

    def __len__(self) -> int:
        return len(self._frames)

    def observe(self, scene: SceneFrame, num_frames: int, step_size: int) -> tuple[SceneFrame | None, ...]:
        """The ``num_frames`` past frames, ``step_size`` history steps apart, before ``scene`` (newest first;
        None: not observed), then ``scene`` is kept as the newest frame."""
        now_s = scene.sim_time_s
        while self._frames and self._frames[-1].sim_time_s >= now_s:
            self._frames.pop()
        horizon_s = num_frames * step_size * HISTORY_FRAME_S + HISTORY_FRAME_S / 2
        while self._frames and self._frames[0].sim_time_s < now_s - horizon_s:
            self._frames.popleft()
        past = tuple(self._nearest(now_s - j * step_size * HISTORY_FRAME_S) for j in range(1, num_frames + 1))
        self._frames.append(scene)
        return past

    def _nearest(self, time_s: float) -> SceneFrame | None:
        """The kept frame nearest in time to ``time_s``, if within half a history step (and float noise)."""
        after = bisect.bisect_left(self._frames, time_s, key=lambda frame: frame.sim_time_s)
        near = [self._frames[i] for i in (after - 1, after) if 0 <= i < len(self._frames)]
        best = min(near, key=lambda frame: abs(frame.sim_time_s - time_s), default=None)
        if best is None or abs(best.sim_time_s - time_s) > HISTORY_FRAME_S / 2 + 1e-6:
            return None
        return best
