"""The vectorized planner of Urban Driver (Scheel et al., CoRL 2021), plain torch.

Input: the scene as polylines (``model.data.vectorize``) rotated into the ego frame here, in torch, so
that a simulated ego pose can carry gradients (the Urban Driver regime). Polyline 0 is the ego.
A PointNet-style local encoder turns each polyline's points into one vector (per-point MLP layers, each
followed by a max-pool over the polyline's points concatenated back onto every point, then a final
max-pool); one global multi-head attention layer lets the ego's vector attend to all valid polylines;
a head maps the result to 12 x (x_m, y_m, yaw_rad) in the ego frame at t = 0.1 .. 1.2 s.

Tensors: ``features`` (B, N, P, POINT_FEATURES) float32, ``point_mask`` (B, N, P) and ``polyline_mask``
(B, N) float32 0/1 (padding rows have 0). The ego row is always valid, so attention is never empty.
"""

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from model.data.vectorize import (
    AGENT_HISTORIES,
    HISTORY_DT_S,
    MAP_POINT_SPACING_M,
    MAX_AGENTS,
    MAX_MAP,
    NUM_POLYLINES,
    POINT_DIMS,
    POINTS_PER_POLYLINE,
    POLYLINE_TYPES,
    RADIUS_M,
    STATIC_DIMS,
    constant_velocity_history,
    history_offsets_s,
    one_hot_type,
    speed_along_heading_mps,
    world_polylines,
)
from model.networks.layers import TrajectoryHead
from model.networks.registry import NetworkConfig, register_network
from model.scene import RoadMap, SceneFrame

POINT_FEATURES = POINT_DIMS + 1 + STATIC_DIMS  # ego-frame x, y, dir, velocity; history index; static
INPUT_NAMES = ("features", "point_mask", "polyline_mask")
_MASKED = 1e4  # added as a negative bias: softmax / max treat the padding as absent, and it stays finite in ONNX


class VectorizedConfig(NetworkConfig):
    dim: int = 128
    local_layers: int = 3
    heads: int = 4
    # Input scales: ego-frame metres, m/s and box metres divided by these so that features are O(1).
    position_scale_m: float = 20.0
    speed_scale_mps: float = 10.0
    extent_scale_m: float = 5.0


def rotate_into(vectors: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """(..., 2) world-frame vectors -> the frame rotated by yaw (cos, sin broadcast to ``vectors[..., 0]``)."""
    x, y = vectors[..., 0], vectors[..., 1]
    return torch.stack([cos * x + sin * y, -sin * x + cos * y], dim=-1)


def ego_frame_features(
    points: torch.Tensor,
    point_mask: torch.Tensor,
    static: torch.Tensor,
    ego_xy_m: torch.Tensor,
    ego_yaw_rad: torch.Tensor,
    ego_speed_mps: torch.Tensor,
    ego_extent_m: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The network's inputs from anchored-world polylines (``WorldPolylines`` batched: (B, N, P, 6),
    (B, N, P), (B, N, S)) and the ego's pose (B, 2), (B,), speed along its heading (B,) and extent (B, 2).

    The ego polyline (row 0) is its constant-velocity history at that speed along its heading, as for the
    agents. The ego's sideways motion is left out on purpose: it lets the network copy its current motion
    instead of reading the lane (tests/test_vectorized.py says by how much). Differentiable in the ego's
    pose and speed. Returns ``features``, ``point_mask``, ``polyline_mask`` with N + 1 rows."""
    batch = points.shape[0]
    offsets = torch.as_tensor(history_offsets_s(), dtype=points.dtype, device=points.device)
    heading = torch.stack([torch.cos(ego_yaw_rad), torch.sin(ego_yaw_rad)], dim=-1)
    ego_velocity_mps = ego_speed_mps[:, None] * heading
    ego_points = torch.cat(
        [
            constant_velocity_history(ego_xy_m, ego_velocity_mps, offsets),
            heading[:, None, :].expand(-1, POINTS_PER_POLYLINE, -1),
            ego_velocity_mps[:, None, :].expand(-1, POINTS_PER_POLYLINE, -1),
        ],
        dim=-1,
    )
    ego_type = torch.as_tensor(one_hot_type("ego"), dtype=points.dtype, device=points.device).expand(batch, -1)
    all_points = torch.cat([ego_points[:, None], points], dim=1)
    all_mask = torch.cat([torch.ones_like(point_mask[:, :1]), point_mask], dim=1)
    all_static = torch.cat([torch.cat([ego_type, ego_extent_m], dim=-1)[:, None], static], dim=1)
    cos, sin = torch.cos(ego_yaw_rad)[:, None, None], torch.sin(ego_yaw_rad)[:, None, None]
    xy = rotate_into(all_points[..., 0:2] - ego_xy_m[:, None, None, :], cos, sin)
    direction = rotate_into(all_points[..., 2:4], cos, sin)
    velocity = rotate_into(all_points[..., 4:6], cos, sin)
    index = torch.linspace(0.0, 1.0, POINTS_PER_POLYLINE, dtype=points.dtype, device=points.device)
    index = index.expand(*all_mask.shape)[..., None]
    static_per_point = all_static[:, :, None, :].expand(-1, -1, POINTS_PER_POLYLINE, -1)
    features = torch.cat([xy, direction, velocity, index, static_per_point], dim=-1) * all_mask[..., None]
    return features, all_mask, (all_mask.sum(dim=-1) > 0).to(points.dtype)


def scene_inputs(
    scenes: Sequence[SceneFrame],
    road_maps: Sequence[RoadMap],
    device: torch.device | str = "cpu",
    histories: Sequence[Sequence[SceneFrame | None]] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The network's inputs for a batch of scenes as the server has them (each anchored at its own ego); the
    agents' histories observed in ``histories`` (each scene's past frames, newest first), else at constant
    velocity."""
    pasts: Sequence[Sequence[SceneFrame | None] | None] = [None] * len(scenes) if histories is None else histories
    polylines = [
        world_polylines(scene, road_map, scene.ego_xy_m, history=past)
        for scene, road_map, past in zip(scenes, road_maps, pasts, strict=True)
    ]

    def stacked(values: list[np.ndarray]) -> torch.Tensor:
        return torch.from_numpy(np.stack(values).astype(np.float32)).to(device)

    return ego_frame_features(
        stacked([p.points for p in polylines]),
        stacked([p.point_mask for p in polylines]),
        stacked([p.static for p in polylines]),
        stacked([np.zeros(2) for _ in scenes]),
        stacked([np.float32(s.ego_yaw_rad) for s in scenes]),
        stacked([speed_along_heading_mps(s.ego_velocity_mps, np.float64(s.ego_yaw_rad)) for s in scenes]),
        stacked([s.ego_extent_m for s in scenes]),
    )


def _masked_max(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Max over dim -2 (points) of (..., P, C) ``values`` where ``mask`` (..., P) is 1."""
    return (values - (1.0 - mask[..., None]) * _MASKED).amax(dim=-2)


class PointNetLayer(nn.Module):
    """Per-point Linear -> LayerNorm -> ReLU to dim/2, concatenated with its max over the polyline."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(dim, dim // 2), nn.LayerNorm(dim // 2), nn.ReLU())

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.mlp(x)
        pooled = _masked_max(h, mask)[..., None, :].expand_as(h)
        return torch.cat([h, pooled], dim=-1)


class GlobalAttention(nn.Module):
    """The ego's token attends to every valid polyline (multi-head), then a feed-forward block."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.norm_q, self.norm_kv = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.q, self.k, self.v, self.out = (nn.Linear(dim, dim) for _ in range(4))
        self.ffn = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, 2 * dim), nn.ReLU(), nn.Linear(2 * dim, dim))

    def forward(self, ego: torch.Tensor, tokens: torch.Tensor, polyline_mask: torch.Tensor) -> torch.Tensor:
        """ego (B, C), tokens (B, N, C), polyline_mask (B, N) -> (B, C)."""
        batch, count, channels = tokens.shape
        head_dim = channels // self.heads
        kv = self.norm_kv(tokens)
        q = self.q(self.norm_q(ego)).reshape(batch, self.heads, 1, head_dim)
        k = self.k(kv).reshape(batch, count, self.heads, head_dim).transpose(1, 2)
        v = self.v(kv).reshape(batch, count, self.heads, head_dim).transpose(1, 2)
        scores = q @ k.transpose(-1, -2) / head_dim**0.5 - (1.0 - polyline_mask)[:, None, None, :] * _MASKED
        attended = (scores.softmax(dim=-1) @ v).reshape(batch, channels)
        x = ego + self.out(attended)
        return x + self.ffn(x)


# How model.data.vectorize builds the polylines, as the checkpoint records them (fixed in code, not configured).
VECTOR_INPUT_SETTINGS: dict[str, Any] = {
    "points_per_polyline": POINTS_PER_POLYLINE,
    "polylines": 1 + NUM_POLYLINES,
    "point_features": POINT_FEATURES,
    "polyline_types": list(POLYLINE_TYPES),
    "max_agents": MAX_AGENTS,
    "max_map_segments": MAX_MAP,
    "radius_m": RADIUS_M,
    "map_point_spacing_m": MAP_POINT_SPACING_M,
    "history_dt_s": HISTORY_DT_S,
}


def agent_history_of(spec: Mapping[str, Any], origin: str) -> str:
    """How the checkpoint's agents' histories were made (its JSON's ``input``): "observed" (past frames) or
    "constant-velocity" (what every checkpoint written before it was recorded was trained on)."""
    history = spec.get("agent_history", "constant-velocity")
    if history not in AGENT_HISTORIES:
        raise ValueError(f"{origin}: agent_history {history!r}, this code builds {', '.join(AGENT_HISTORIES)}")
    return str(history)


def check_vector_input(spec: Mapping[str, Any], origin: str) -> None:
    """Refuse a checkpoint whose recorded polylines (its JSON's ``input``) this code builds otherwise; a setting
    it does not record (a checkpoint written before it was) is taken as this code's, with a warning."""
    missing = [key for key in VECTOR_INPUT_SETTINGS if key not in spec]
    differing = [
        f"{key} {spec[key]!r} (this code: {value!r})"
        for key, value in VECTOR_INPUT_SETTINGS.items()
        if key in spec and spec[key] != value
    ]
    if differing:
        raise ValueError(f"{origin}: the network was trained on other polylines: {'; '.join(differing)}")
    if missing:
        warnings.warn(
            f"{origin} does not record {', '.join(missing)} of its polylines (written before they were): "
            "read as this code's",
            stacklevel=2,
        )


@register_network("vectorized", VectorizedConfig)
class VectorizedPlanner(nn.Module):
    """Urban Driver's network; plans from SceneFrame / RoadMap, no raster."""

    needs_raster = False
    input_spec = {
        "layout": "polylines: features (B, N, P, F), point_mask (B, N, P), polyline_mask (B, N) float32",
        "built_by": "model.networks.vectorized.scene_inputs from SceneFrame + RoadMap (ego frame, ego row 0)",
        **VECTOR_INPUT_SETTINGS,
    }
    feature_scale: torch.Tensor  # a buffer (register_buffer in __init__)

    def __init__(self, config: VectorizedConfig) -> None:
        super().__init__()
        if config.dim % 2 or config.dim % config.heads:
            raise ValueError(f"dim {config.dim} must be even and divisible by heads {config.heads}")
        self.config = config
        scale = np.ones(POINT_FEATURES, dtype=np.float32)
        scale[0:2], scale[4:6] = config.position_scale_m, config.speed_scale_mps
        scale[POINT_DIMS + 1 + len(POLYLINE_TYPES) :] = config.extent_scale_m
        self.register_buffer("feature_scale", torch.from_numpy(1.0 / scale), persistent=False)
        self.embed = nn.Linear(POINT_FEATURES, config.dim)
        self.local = nn.ModuleList(PointNetLayer(config.dim) for _ in range(config.local_layers))
        self.attention = GlobalAttention(config.dim, config.heads)
        self.head = TrajectoryHead(config.dim, hidden=config.dim)

    def forward_features(
        self, features: torch.Tensor, point_mask: torch.Tensor, polyline_mask: torch.Tensor
    ) -> torch.Tensor:
        """(B, N, P, F), (B, N, P), (B, N) -> the ego's attended vector (B, dim)."""
        x = self.embed(features * self.feature_scale)
        for layer in self.local:
            x = layer(x, point_mask)
        tokens = _masked_max(x, point_mask) * polyline_mask[..., None]
        return self.attention(tokens[:, 0], tokens, polyline_mask)

    def forward(self, features: torch.Tensor, point_mask: torch.Tensor, polyline_mask: torch.Tensor) -> torch.Tensor:
        """-> (B, 12, 3) x_m, y_m, yaw_rad in the ego frame."""
        return self.head(self.forward_features(features, point_mask, polyline_mask))

    def example_inputs(self, batch: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """Random inputs of the server's shapes (export and its parity check), the last polyline padding."""
        features = torch.randn(batch, 1 + NUM_POLYLINES, POINTS_PER_POLYLINE, POINT_FEATURES, generator=generator)
        point_mask = (torch.rand(batch, 1 + NUM_POLYLINES, POINTS_PER_POLYLINE, generator=generator) > 0.3).float()
        point_mask[:, 0] = 1.0
        point_mask[:, -1] = 0.0
        polyline_mask = (point_mask.sum(-1) > 0).float()
        return dict(zip(INPUT_NAMES, (features * point_mask[..., None], point_mask, polyline_mask), strict=True))
