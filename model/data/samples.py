"""Ego planning samples as l5kit's EgoDataset makes them, numpy only.

For frame i of a scene: the raster of frame i, and the ego's poses at frames i+1 .. i+12 (1.2 s at
10 Hz) in the ego frame of frame i (x forward, y left, metres; yaw relative to the ego's heading,
wrapped to (-pi, pi]). Futures past the scene's last frame have availability 0 and zero targets.

With a raster config of history k and step s, the raster also draws frames i - s, .., i - k s, with
l5kit's sampling rule (``l5kit.sampling.get_history_slice`` over the scene's own frames): a past frame
before the scene's first frame does not exist, so its channels stay empty and its availability is 0.
"""

from dataclasses import dataclass

import numpy as np

from model.data.l5kit_zarr import L5kitZarr
from model.raster import DEFAULT_CONFIG, RasterConfig, rasterize
from model.scene import wrap_angle

FUTURE_NUM_FRAMES = 12


@dataclass(frozen=True)
class EgoTargets:
    """Targets of every frame of a dataset: (F, T, 2) metres, (F, T, 1) rad, (F, T) float32 0/1."""

    positions_m: np.ndarray
    yaws_rad: np.ndarray
    availabilities: np.ndarray


def history_frame_indices(
    frame_index: int, scene_start: int, num_frames: int, step_size: int
) -> tuple[list[int], np.ndarray]:
    """The dataset frames ``frame_index - s, .., frame_index - k s`` that exist in the scene starting at
    ``scene_start`` (newest first; l5kit cuts the history slice there), and the (k,) float32 availability of
    each of the k past frames."""
    wanted = frame_index - step_size * np.arange(1, num_frames + 1)
    available = wanted >= scene_start
    return wanted[available].tolist(), available.astype(np.float32)


def ego_targets(
    ego_xy_m: np.ndarray, ego_yaw_rad: np.ndarray, frame_scene: np.ndarray, future_num_frames: int = FUTURE_NUM_FRAMES
) -> EgoTargets:
    """Future ego poses of all F frames at once, each in its own frame's ego frame."""
    count = len(ego_xy_m)
    future = np.arange(count)[:, None] + np.arange(1, future_num_frames + 1)[None, :]  # (F, T) frame indices
    clipped = np.minimum(future, max(count - 1, 0))
    available = (future < count) & (frame_scene[clipped] == frame_scene[:, None])
    delta = ego_xy_m[clipped] - ego_xy_m[:, None, :]
    c, s = np.cos(ego_yaw_rad)[:, None], np.sin(ego_yaw_rad)[:, None]
    positions = np.stack([c * delta[..., 0] + s * delta[..., 1], -s * delta[..., 0] + c * delta[..., 1]], axis=-1)
    yaws = wrap_angle(ego_yaw_rad[clipped] - ego_yaw_rad[:, None])
    return EgoTargets(
        positions_m=np.where(available[..., None], positions, 0.0).astype(np.float32),
        yaws_rad=np.where(available, yaws, 0.0)[..., None].astype(np.float32),
        availabilities=available.astype(np.float32),
    )


class EgoSamples:
    """Samples of one dataset: ``len(samples)`` frames, ``samples[i]`` -> dict of numpy arrays (image HWC)."""

    def __init__(
        self, dataset: L5kitZarr, config: RasterConfig = DEFAULT_CONFIG, future_num_frames: int = FUTURE_NUM_FRAMES
    ) -> None:
        self.dataset = dataset
        self.config = config
        self.targets = ego_targets(dataset.ego_xy_m, dataset.ego_yaw_rad, dataset.frame_scene, future_num_frames)

    def __len__(self) -> int:
        return self.dataset.num_frames

    def __getitem__(self, frame_index: int) -> dict[str, np.ndarray]:
        """``image`` (H, W, C) float32 (C: the config's channels); ``target_positions`` (T, 2), ``target_yaws``
        (T, 1), ``target_availabilities`` (T,); with history, ``history_availabilities`` (k,): all float32."""
        scene = int(self.dataset.frame_scene[frame_index])
        past, available = history_frame_indices(
            frame_index,
            self.dataset.scene_frame_range(scene).start,
            self.config.history_num_frames,
            self.config.history_step_size,
        )
        history = {"history_availabilities": available} if self.config.history_num_frames else {}
        return {
            "image": rasterize(
                self.dataset.scene_frame(frame_index),
                self.dataset.road_map(scene),
                self.config,
                active_faces=self.dataset.active_faces(frame_index),
                history=[self.dataset.scene_frame(i) for i in past],
            ),
            **history,
            "target_positions": self.targets.positions_m[frame_index],
            "target_yaws": self.targets.yaws_rad[frame_index],
            "target_availabilities": self.targets.availabilities[frame_index],
        }
