"""Trajectory networks: BCSSN and the paper's baselines, behind one registry (timm-style).

Every network maps a raster batch (B, 5, 224, 224) float32 in [0, 1] to (B, 12, 3) ego-frame
waypoints (x_m, y_m, yaw_rad) at t = 0.1 .. 1.2 s. Importing this package registers them all.
"""

from model.networks import bcssn, repvgg, resnet, vectorized, vit  # noqa: F401  (registration side effect)
from model.networks.inference import prepare_for_inference
from model.networks.profile import count_flops, count_parameters
from model.networks.registry import create_network, list_networks, network_config

__all__ = [
    "count_flops",
    "count_parameters",
    "create_network",
    "list_networks",
    "network_config",
    "prepare_for_inference",
]
