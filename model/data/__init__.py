"""l5kit zarr v2 data: the format (``l5kit_format``), reading (``l5kit_zarr``), writing (``writer``),
l5kit's semantic map (``semantic_map``, ``semantic_map_proto``), dataset directories with their map and
meta.json (``dataset_dir``), ego planning samples (``samples``) and the torch dataset (``dataset``,
imported on its own: torch)."""

from model.data.l5kit_zarr import L5kitZarr
from model.data.samples import EgoSamples, ego_targets
from model.data.writer import ZarrEpisodeWriter

__all__ = ["EgoSamples", "L5kitZarr", "ZarrEpisodeWriter", "ego_targets"]
