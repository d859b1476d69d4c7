"""``VectorUnrollDataset``: windows of consecutive logged frames as polylines, for the vectorized regimes.

An item is a window of ``steps`` frames of one scene starting at frame i: the polylines of each frame
(agents and map from the log, selected around the *logged* ego of that frame, anchored at the logged
ego of frame i), and the logged ego poses of frames i .. i + steps - 1 + 12 (what every step's plan
and the simulated ego are compared with). With ``steps`` 1 it is the open-loop (BC) sample of frame i.

With ``agent_history="observed"`` each agent's history points are its logged states in the frame's past
frames, read with l5kit's sampling rule (``model.data.samples.history_frame_indices``: frames before the
scene's first one do not exist, and their points are masked), as the server gives them from the world's
observed scenes; with ``"constant-velocity"`` (checkpoints before) they are extrapolated from the frame.
"""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from model.data.l5kit_zarr import L5kitZarr
from model.data.samples import FUTURE_NUM_FRAMES, history_frame_indices
from model.data.vectorize import AGENT_HISTORIES, POINTS_PER_POLYLINE, speed_along_heading_mps, world_polylines
from model.scene import SceneFrame


class VectorUnrollDataset(Dataset):
    """Items are dicts of float32 tensors (T = ``steps``, L = T + 12 logged poses, index 0 = frame i):

    ``points`` (T, N, P, 6), ``point_mask`` (T, N, P), ``static`` (T, N, S): polylines per step;
    ``log_xy`` (L, 2) metres, anchored world frame (frame i's ego at the origin); ``log_yaw`` (L,) rad;
    ``log_available`` (L,) 1 where that frame exists in the scene; ``ego_speed`` () m/s along the
    ego's heading at frame i (the component of its finite-difference velocity); ``ego_extent`` (2,) length,
    width in metres.
    """

    def __init__(
        self,
        paths: str | Path | Sequence[str | Path],
        steps: int = 1,
        future_num_frames: int = FUTURE_NUM_FRAMES,
        agent_history: str = "observed",
    ) -> None:
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if agent_history not in AGENT_HISTORIES:
            raise ValueError(f"agent_history {agent_history!r}: one of {', '.join(AGENT_HISTORIES)}")
        self.agent_history = agent_history  # what a checkpoint trained on these items records
        path_list = [paths] if isinstance(paths, (str, Path)) else list(paths)
        self.sources = [L5kitZarr(p) for p in path_list]
        self.steps = steps
        self.future_num_frames = future_num_frames
        self.windows: list[tuple[int, int]] = []  # (source, first frame) of every window inside one scene
        for source, data in enumerate(self.sources):
            for scene in range(data.num_scenes):
                frames = data.scene_frame_range(scene)
                self.windows += [(source, start) for start in range(frames.start, frames.stop - steps + 1)]

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        source, start = self.windows[index]
        data = self.sources[source]
        scene = int(data.frame_scene[start])
        road_map = data.road_map(scene)
        anchor = data.ego_xy_m[start]
        polylines = [
            world_polylines(
                data.scene_frame(frame),
                road_map,
                anchor,
                center_xy_m=data.ego_xy_m[frame],
                history=self._past(data, frame),
            )
            for frame in range(start, start + self.steps)
        ]
        logged = np.arange(start, start + self.steps + self.future_num_frames)
        available = logged < data.scene_frame_range(scene).stop
        clipped = np.where(available, logged, start)
        item = {
            "points": np.stack([p.points for p in polylines]),
            "point_mask": np.stack([p.point_mask for p in polylines]),
            "static": np.stack([p.static for p in polylines]),
            "log_xy": data.ego_xy_m[clipped] - anchor,
            "log_yaw": data.ego_yaw_rad[clipped],
            "log_available": available,
            "ego_speed": speed_along_heading_mps(data.ego_velocity_mps[start], data.ego_yaw_rad[start]),
            "ego_extent": data.scene_ego_extent_m[scene],
        }
        return {key: torch.from_numpy(np.asarray(value, dtype=np.float32)) for key, value in item.items()}

    def _past(self, data: L5kitZarr, frame: int) -> list[SceneFrame | None] | None:
        """The frame's past frames for the agents' histories (newest first; those before the scene's start are
        left out, i.e. not observed), or None for constant-velocity histories."""
        if self.agent_history != "observed":
            return None
        start = data.scene_frame_range(int(data.frame_scene[frame])).start
        past, _ = history_frame_indices(frame, start, POINTS_PER_POLYLINE - 1, 1)
        return [data.scene_frame(i) for i in past]
