"""``EgoPlanningDataset``: the torch Dataset over one or more l5kit zarr files or dataset directories (real
or recorded; a directory brings its semantic map, see ``dataset_dir``)."""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from model.data.dataset_dir import open_dataset
from model.data.samples import FUTURE_NUM_FRAMES, EgoSamples
from model.raster import DEFAULT_CONFIG, RasterConfig


class EgoPlanningDataset(Dataset):
    """Every frame of every file, in order. Items are dicts of float32 tensors:

    ``image`` (5, H, W) CHW in [0, 1]; ``target_positions`` (T, 2) metres and ``target_yaws`` (T, 1) rad
    in the ego frame of the item's frame; ``target_availabilities`` (T,) 1 where the future frame exists.
    The files are read into memory on construction; rasters are drawn on demand (about 1 ms each).
    """

    def __init__(
        self,
        paths: str | Path | Sequence[str | Path],
        config: RasterConfig = DEFAULT_CONFIG,
        future_num_frames: int = FUTURE_NUM_FRAMES,
    ) -> None:
        path_list = [paths] if isinstance(paths, (str, Path)) else list(paths)
        self.raster_config = config  # what a checkpoint trained on these items records (model.training.trainer)
        self.sources = [EgoSamples(open_dataset(p), config, future_num_frames) for p in path_list]
        self._offsets = np.cumsum([0] + [len(s) for s in self.sources])

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """(source index, frame index within that file) of a dataset index."""
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        source = int(np.searchsorted(self._offsets, index, side="right") - 1)
        return source, index - int(self._offsets[source])

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        source, frame = self.locate(index)
        sample = self.sources[source][frame]
        image = np.ascontiguousarray(sample.pop("image").transpose(2, 0, 1))
        # Copies of the targets: the per-file target arrays are shared by every item.
        return {"image": torch.from_numpy(image), **{k: torch.from_numpy(np.array(v)) for k, v in sample.items()}}
