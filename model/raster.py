"""Bird's-eye-view rasterizer in l5kit's ``py_semantic`` convention.

``rasterize(frame, road_map)`` turns a :class:`~model.scene.SceneFrame` (planner world frame) and the
episode's :class:`~model.scene.RoadMap` into a ``(224, 224, 5)`` float32 image in [0, 1], HWC, with
channels ``[agents, ego, map R, map G, map B]``. The server (closed loop) and the training data use
this one function, so the network sees the same picture in both.

History (``RasterConfig(history_num_frames=k, history_step_size=s)``, l5kit's ``BoxRasterizer`` layout):
``rasterize(frame, road_map, config, history=past)`` with ``past`` the frames ``s, 2s, .., ks`` steps (0.1 s
each) back, newest first, ``None`` where that frame was not observed, gives ``2 (k + 1) + 3`` channels:
the agents of the current frame and of each past frame (current first), then the ego of each, then the
map of the current frame, every box drawn in the *current* ego's raster frame. A frame that does not
exist (before a scene's or an episode's start) leaves its two channels empty, as l5kit's rasterizer
does when the history slice is cut at the scene's first frame; an agent absent from a past frame is not
in that frame's channel.

Geometry (l5kit's ``RenderContext`` with ``set_origin_to_bottom=True``): 0.5 m per pixel, the ego
centre at 25 % of the width from the left and at half the height. A point (x forward, y left) in the
ego frame, in metres, lands at

    col = x / 0.5 + 56          row = 112 - y / 0.5

where (col, row) are cv2 sub-pixel coordinates: integer values are pixel *centres*, so the ego centre
is the centre of pixel ``image[112, 56]``. Ahead of the ego is to the right, the ego's left is up
(rows decrease), like a plot with its origin at the bottom left::

        col 0                col 56                            col 223
    row 0  +--------------------+----------------------------------+
           |                    |   agent 10 m ahead, 5 m left     |
           |                    |       -> image[102, 76]          |
    row 112|                 [ego>  ---- +x (forward) ---->        |
           |                    |                                  |
    row 223+--------------------+----------------------------------+
                              (+y, the ego's left, points up)

Drawing: agents and the ego are oriented boxes (length along their yaw, width across), filled
anti-aliased at 1/512 px (``shift=9``); the agents channel holds every agent of the frame (callers
filter first, e.g. l5kit's label filter). Map: the lane area between each lane's two boundaries filled
lane by lane, both boundaries drawn as lane lines coloured by the state of the active traffic-light face
that controls the lane (red, yellow, green; l5kit's lane colour otherwise), crosswalks drawn as closed
outlines. Two styles (``RasterConfig.style``):

- ``"l5kit"``: l5kit's ``py_semantic`` exactly. All boxes of a channel in one ``cv2.fillPoly`` with
  coordinates truncated as l5kit truncates them: the anti-aliased edge makes a box about 1.3 px larger
  than its size in each direction, and where two boxes of one channel overlap the even-odd fill leaves
  their intersection empty. White background, anti-aliased near-black road, each boundary first
  resampled to 20 points (l5kit's ``INTER_ENSURE_LEN``).
- ``"bcssn"`` (the default: what the shipped checkpoints were trained on; on l5kit's boxes the shipped
  BCSSN collided twice as often in the closed-loop suite). Boxes shrunk by cv2's anti-aliasing growth
  and filled one by one, so a box's pixel sum is its area and overlapping boxes are both filled; a
  black background, so an absent map is three all-zero channels like an empty agents channel; a
  mid-grey road filled without anti-aliasing on the map's own vertices; lane lines and crosswalks in
  l5kit's colours.
"""

import warnings
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import cv2
import numpy as np

from model.scene import MapCache, RoadMap, SceneFrame

NUM_CHANNELS = 5
CHANNEL_NAMES: tuple[str, ...] = ("agents", "ego", "map_r", "map_g", "map_b")

LANE_LINE_RGB: tuple[int, int, int] = (255, 217, 82)  # l5kit's lane colour without traffic light
CROSSWALK_RGB: tuple[int, int, int] = (255, 117, 69)  # l5kit's crosswalk colour
# l5kit's lane colours under an active traffic-light face of each colour (``RoadMap.face_colors``).
FACE_RGB: dict[str, tuple[int, int, int]] = {"red": (255, 0, 0), "green": (0, 255, 0), "yellow": (255, 255, 0)}
BOUNDARY_POINTS = 20  # l5kit resamples both boundaries of every lane to this many points


@dataclass(frozen=True)
class RasterStyle:
    """How boxes and map are drawn (colours RGB, 0..255)."""

    l5kit_exact: bool  # l5kit's boxes (one fillPoly per channel) and truncated coordinates; else area-true
    # boxes one by one and rounded coordinates
    background: int
    road_rgb: tuple[int, int, int]
    road_line_type: int  # cv2 line type of the lane-area fill
    boundary_points: int | None  # resample each lane boundary to this many points (None: as the map has them)


RASTER_STYLES: dict[str, RasterStyle] = {
    "l5kit": RasterStyle(
        l5kit_exact=True,
        background=255,
        road_rgb=(17, 17, 31),
        road_line_type=cv2.LINE_AA,
        boundary_points=BOUNDARY_POINTS,
    ),
    "bcssn": RasterStyle(
        l5kit_exact=False, background=0, road_rgb=(128, 128, 128), road_line_type=cv2.LINE_8, boundary_points=None
    ),
}
LANE_AREA_RGB: tuple[int, int, int] = RASTER_STYLES["bcssn"].road_rgb

# cv2 draws integer coordinates; with ``shift`` bits they are fixed point, i.e. 1/512 px precision.
_CV2_SHIFT = 9
_CV2_SCALE = float(1 << _CV2_SHIFT)
# cv2's anti-aliased fill grows a polygon by about this much on every side (measured against exact
# pixel coverage of random boxes); the bcssn style shrinks boxes by it so their drawn area is their true area.
_CV2_AA_GROWTH_PX = 0.65


RasterStyleName = Literal["l5kit", "bcssn"]
RASTER_STYLE_NAMES: tuple[str, ...] = get_args(RasterStyleName)


@dataclass(frozen=True)
class RasterConfig:
    """Raster geometry and drawing style. ``ego_center`` is (from the left, from the bottom) as fractions of the
    size."""

    size_px: int = 224
    pixel_size_m: float = 0.5
    ego_center: tuple[float, float] = (0.25, 0.5)
    style: RasterStyleName = "bcssn"
    history_num_frames: int = 0  # past frames drawn besides the current one (l5kit's history_num_frames)
    history_step_size: int = 1  # 0.1 s frames between two drawn ones (l5kit 1.5.0 knows 1 only)

    def __post_init__(self) -> None:
        if self.history_num_frames < 0 or self.history_step_size < 1:
            raise ValueError(
                f"history_num_frames must be >= 0 and history_step_size >= 1, got {self.history_num_frames} "
                f"and {self.history_step_size}"
            )

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Agents of each frame (current first), the ego of each, then the map; history 0: ``CHANNEL_NAMES``."""
        back = [f"_t-{j * self.history_step_size}" if j else "" for j in range(self.history_num_frames + 1)]
        return (*(f"agents{b}" for b in back), *(f"ego{b}" for b in back), *CHANNEL_NAMES[2:])

    @property
    def num_channels(self) -> int:
        return len(self.channel_names)

    @property
    def radius_m(self) -> float:
        """Distance from the ego centre to the farthest raster corner, metres (for culling)."""
        cx, cy = self.ego_center
        far_x = max(cx, 1.0 - cx) * self.size_px * self.pixel_size_m
        far_y = max(cy, 1.0 - cy) * self.size_px * self.pixel_size_m
        return float(np.hypot(far_x, far_y))


DEFAULT_CONFIG = RasterConfig()
L5KIT_CONFIG = RasterConfig(style="l5kit")


def raster_spec(config: RasterConfig) -> dict[str, Any]:
    """``config`` as JSON values, as a checkpoint records the rasters its network was trained on."""
    return {
        "channels": list(config.channel_names),
        "size_px": [config.size_px, config.size_px],
        "pixel_size_m": config.pixel_size_m,
        "ego_center": list(config.ego_center),
        "style": config.style,
        "history_num_frames": config.history_num_frames,
        "history_step_size": config.history_step_size,
    }


def raster_config_from_spec(spec: Mapping[str, Any], origin: str) -> RasterConfig:
    """The RasterConfig ``raster_spec`` wrote. A spec without a style (written before styles were recorded)
    is read in the default style, with a warning that names ``origin``; one without history fields (written
    before history) is history 0; a spec of other channels than its history's, a non-square raster or an
    unknown style is an error."""
    height, width = spec.get("size_px", (DEFAULT_CONFIG.size_px, DEFAULT_CONFIG.size_px))
    if height != width:
        raise ValueError(f"{origin}: a {height} x {width} raster; this rasterizer draws square ones")
    style = spec.get("style")
    if style is None:
        style = DEFAULT_CONFIG.style
        warnings.warn(
            f"{origin} does not record its raster style (written before styles were, or by another tool): read "
            f"as the default style {style!r}",
            stacklevel=2,
        )
    if style not in RASTER_STYLE_NAMES:
        raise ValueError(f"{origin}: unknown raster style {style!r}; known: {', '.join(RASTER_STYLE_NAMES)}")
    center = spec.get("ego_center", DEFAULT_CONFIG.ego_center)
    config = RasterConfig(
        size_px=int(height),
        pixel_size_m=float(spec.get("pixel_size_m", DEFAULT_CONFIG.pixel_size_m)),
        ego_center=(float(center[0]), float(center[1])),
        style=style,
        history_num_frames=int(spec.get("history_num_frames", 0)),
        history_step_size=int(spec.get("history_step_size", 1)),
    )
    if list(spec.get("channels", config.channel_names)) != list(config.channel_names):
        raise ValueError(
            f"{origin}: raster channels {spec['channels']}, this rasterizer draws {list(config.channel_names)}"
        )
    return config


def raster_from_ego(config: RasterConfig = DEFAULT_CONFIG) -> np.ndarray:
    """3x3 homogeneous matrix: ego frame (x forward, y left; metres) -> raster (col, row; pixels)."""
    scale = 1.0 / config.pixel_size_m
    center_col = config.ego_center[0] * config.size_px
    # Origin at the bottom: the image's row axis points down, the ego's y axis points up.
    center_row = config.size_px - config.ego_center[1] * config.size_px
    return np.array([[scale, 0.0, center_col], [0.0, -scale, center_row], [0.0, 0.0, 1.0]])


def raster_from_world(ego_xy_m: np.ndarray, ego_yaw_rad: float, config: RasterConfig = DEFAULT_CONFIG) -> np.ndarray:
    """3x3 homogeneous matrix: planner world frame (metres) -> raster (col, row; pixels)."""
    c, s = np.cos(ego_yaw_rad), np.sin(ego_yaw_rad)
    ego_from_world = np.array(
        [[c, s, -(c * ego_xy_m[0] + s * ego_xy_m[1])], [-s, c, s * ego_xy_m[0] - c * ego_xy_m[1]], [0.0, 0.0, 1.0]]
    )
    return raster_from_ego(config) @ ego_from_world


def _apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(..., 2) points through the affine part of a 3x3 matrix."""
    return points @ matrix[:2, :2].T + matrix[:2, 2]


def _fixed_point(points_px: np.ndarray, truncate: bool = True) -> np.ndarray:
    """Float pixel coordinates -> int32 for cv2 calls with ``shift=_CV2_SHIFT``: truncated toward zero as l5kit
    does, or rounded (the bcssn style's boxes; either moves an edge by under 1/512 px)."""
    scaled = points_px * _CV2_SCALE
    return (scaled if truncate else np.round(scaled)).astype(np.int32)


def box_corners_world(xy_m: np.ndarray, yaw_rad: np.ndarray, extent_m: np.ndarray) -> np.ndarray:
    """(N, 4, 2) corners of oriented boxes (centre, yaw, (length, width)), world frame, in drawing order."""
    half = np.asarray(extent_m, dtype=np.float64)[:, None, :2] / 2.0
    unit = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])
    local = unit[None] * half  # (N, 4, 2) in each box's own frame
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y], axis=-1) + np.asarray(xy_m, dtype=np.float64)[:, None, :]


def _draw_boxes(
    image: np.ndarray,
    matrix: np.ndarray,
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    extent_m: np.ndarray,
    ego_xy_m: np.ndarray,
    config: RasterConfig,
) -> None:
    """Fill the boxes near the ego into the uint8 single-channel ``image`` (255 inside), in the config's style."""
    xy_m = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    if len(xy_m) == 0:
        return
    extent_m = np.asarray(extent_m, dtype=np.float64).reshape(len(xy_m), -1)[:, :2]  # (length, width)
    # Culling keeps far-away boxes out of cv2, whose fixed-point coordinates would overflow int32.
    reach = config.radius_m + np.hypot(extent_m[:, 0], extent_m[:, 1]) / 2.0
    near = np.hypot(*(xy_m - ego_xy_m).T) < reach
    if not near.any():
        return
    yaw_rad = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)[near]
    if RASTER_STYLES[config.style].l5kit_exact:
        corners = box_corners_world(xy_m[near], yaw_rad, extent_m[near])
        cv2.fillPoly(image, list(_fixed_point(_apply(matrix, corners))), 255, lineType=cv2.LINE_AA, shift=_CV2_SHIFT)
        return
    drawn_extent_m = np.maximum(extent_m[near] - 2.0 * _CV2_AA_GROWTH_PX * config.pixel_size_m, 0.0)
    corners = box_corners_world(xy_m[near], yaw_rad, drawn_extent_m)
    for box in _fixed_point(_apply(matrix, corners), truncate=False):
        cv2.fillConvexPoly(image, box, 255, lineType=cv2.LINE_AA, shift=_CV2_SHIFT)


@dataclass(frozen=True)
class PreparedMap:
    """A RoadMap in arrays made for fast culling and drawing (world frame, metres)."""

    lane_areas: tuple[np.ndarray, ...]  # (K, 2) polygon per lane: left boundary, then right reversed
    lane_lines: tuple[np.ndarray, ...]  # (K, 2) boundary polylines, two per lane: left, right reversed
    crosswalks: tuple[np.ndarray, ...]  # (K, 2) closed outlines
    lane_bounds: np.ndarray  # (L, 2, 2) [[x_min, y_min], [x_max, y_max]] per lane area
    crosswalk_bounds: np.ndarray  # (C, 2, 2)
    lane_controls: tuple[tuple[str, ...], ...]  # per lane: ids of the traffic-light faces that control it
    face_colors: dict[str, str]  # face id -> "red" | "yellow" | "green"


def _bounds(polygons: tuple[np.ndarray, ...]) -> np.ndarray:
    if not polygons:
        return np.zeros((0, 2, 2))
    return np.stack([np.stack([p.min(axis=0), p.max(axis=0)]) for p in polygons])


def resample_polyline(points: np.ndarray, count: int) -> np.ndarray:
    """(count, 2) points evenly spaced along the polyline ``points`` (K, 2), both ends kept (l5kit's
    ``INTER_ENSURE_LEN``)."""
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=-1))])
    steps = np.linspace(0.0, along[-1], count)
    return np.stack([np.interp(steps, along, points[:, 0]), np.interp(steps, along, points[:, 1])], axis=-1)


def prepare_map(road_map: RoadMap, style: RasterStyle = RASTER_STYLES["bcssn"]) -> PreparedMap:
    """Precompute lane polygons, lane lines and bounding boxes of ``road_map`` (done once per map and style)."""
    lefts = [np.asarray(b, dtype=np.float64).reshape(-1, 2) for b in road_map.left_boundaries]
    rights = [np.asarray(b, dtype=np.float64).reshape(-1, 2) for b in road_map.right_boundaries]
    if style.boundary_points is not None:
        lefts = [resample_polyline(line, style.boundary_points) for line in lefts]
        rights = [resample_polyline(line, style.boundary_points) for line in rights]
    lane_areas = tuple(np.concatenate([left, right[::-1]]) for left, right in zip(lefts, rights, strict=True))
    lane_lines = tuple(line for left, right in zip(lefts, rights, strict=True) for line in (left, right[::-1]))
    crosswalks = tuple(np.asarray(c, dtype=np.float64).reshape(-1, 2) for c in road_map.crosswalks)
    controls = tuple(road_map.lane_traffic_controls) or ((),) * len(lane_areas)
    return PreparedMap(
        lane_areas,
        lane_lines,
        crosswalks,
        _bounds(lane_areas),
        _bounds(crosswalks),
        controls,
        dict(road_map.face_colors),
    )


# Per style, the prepared form of every map still alive (a server rasterizes each world's map every step).
_PREPARED_MAPS: dict[str, MapCache[PreparedMap]] = {name: MapCache() for name in RASTER_STYLES}


def prepared_map(road_map: RoadMap, style: str = "bcssn") -> PreparedMap:
    """``prepare_map`` once per map object and style, for as long as the map lives."""
    return _PREPARED_MAPS[style].get(road_map, lambda: prepare_map(road_map, RASTER_STYLES[style]))


def _view_bounds_world(matrix: np.ndarray, config: RasterConfig) -> np.ndarray:
    """(2, 2) [[x_min, y_min], [x_max, y_max]] world-frame box around the raster's four corners, metres."""
    edge = config.size_px - 0.5  # pixel centres are integers: the image spans -0.5 .. size - 0.5
    corners_px = np.array([[-0.5, -0.5], [edge, -0.5], [edge, edge], [-0.5, edge]])
    corners_m = _apply(np.linalg.inv(matrix), corners_px)
    return np.stack([corners_m.min(axis=0), corners_m.max(axis=0)])


def _visible(bounds: np.ndarray, view: np.ndarray) -> np.ndarray:
    """Indices of the boxes ``bounds`` (N, 2, 2) that intersect the box ``view`` (2, 2)."""
    if len(bounds) == 0:
        return np.zeros(0, dtype=np.int64)
    inside = np.all((bounds[:, 0] < view[1]) & (bounds[:, 1] > view[0]), axis=1)
    return np.nonzero(inside)[0]


def _to_raster(polylines: list[np.ndarray], matrix: np.ndarray, truncate: bool) -> list[np.ndarray]:
    """Transform many polylines with one matrix product, back into per-polyline int32 arrays."""
    if not polylines:
        return []
    stacked = _fixed_point(_apply(matrix, np.concatenate(polylines)), truncate)
    return np.split(stacked, np.cumsum([len(p) for p in polylines])[:-1])


def _lane_colour(controls: tuple[str, ...], prepared: PreparedMap, active_faces: Collection[str]) -> tuple[int, ...]:
    """l5kit's lane colour: that of an active face controlling the lane (the last by id if several), else the
    plain lane colour."""
    colour = LANE_LINE_RGB
    for face in sorted(set(controls).intersection(active_faces)):
        colour = FACE_RGB.get(prepared.face_colors.get(face, ""), colour)
    return colour


def _draw_map(
    image: np.ndarray,
    matrix: np.ndarray,
    prepared: PreparedMap,
    style: RasterStyle,
    view: np.ndarray,
    active_faces: Collection[str],
) -> None:
    """Lane areas, lane lines and crosswalks that meet the world box ``view`` into the uint8 RGB ``image``, in
    l5kit's order."""
    lanes = _visible(prepared.lane_bounds, view)
    # One fillPoly per lane: a single call would XOR overlapping lanes (junctions) into holes.
    for area in _to_raster([prepared.lane_areas[i] for i in lanes], matrix, style.l5kit_exact):
        cv2.fillPoly(image, [area], style.road_rgb, lineType=style.road_line_type, shift=_CV2_SHIFT)
    # Lines of one colour in one call, colours in the order their first lane comes (as l5kit draws them).
    by_colour: dict[tuple[int, ...], list[np.ndarray]] = {}
    for i in lanes:
        lines = by_colour.setdefault(_lane_colour(prepared.lane_controls[i], prepared, active_faces), [])
        lines.extend(prepared.lane_lines[2 * i : 2 * i + 2])
    for colour, lines in by_colour.items():
        cv2.polylines(
            image, _to_raster(lines, matrix, style.l5kit_exact), False, colour, lineType=cv2.LINE_AA, shift=_CV2_SHIFT
        )
    crossings = _to_raster(
        [prepared.crosswalks[i] for i in _visible(prepared.crosswalk_bounds, view)], matrix, style.l5kit_exact
    )
    if crossings:
        cv2.polylines(image, crossings, True, CROSSWALK_RGB, lineType=cv2.LINE_AA, shift=_CV2_SHIFT)


def render_boxes(
    frame: SceneFrame,
    matrix: np.ndarray,
    config: RasterConfig = DEFAULT_CONFIG,
    history: Sequence[SceneFrame | None] = (),
) -> np.ndarray:
    """(H, W, 2 (k + 1)) uint8 box channels: the agents of ``frame`` and of each of its ``history`` frames (k of
    ``config``; newest first, None or missing: not observed, left empty), then the ego of each; ``matrix`` is
    ``raster_from_world`` of the frame's ego, in which every frame is drawn."""
    frames = history_frames(frame, history, config)
    size = config.size_px
    ego_xy = np.asarray(frame.ego_xy_m, dtype=np.float64)[:2]  # the culling centre of every frame
    # Channels first: cv2 draws into contiguous (H, W) planes of the stack.
    boxes = np.zeros((2 * len(frames), size, size), dtype=np.uint8)
    for i, past in enumerate(frames):
        if past is None:
            continue
        agents, ego = boxes[i], boxes[len(frames) + i]
        _draw_boxes(agents, matrix, past.agents_xy_m, past.agents_yaw_rad, past.agents_extent_m, ego_xy, config)
        past_ego = np.asarray(past.ego_xy_m, dtype=np.float64)[:2]
        _draw_boxes(
            ego,
            matrix,
            past_ego[None],
            np.array([past.ego_yaw_rad]),
            np.asarray(past.ego_extent_m)[None],
            ego_xy,
            config,
        )
    return boxes.transpose(1, 2, 0)


def history_frames(
    frame: SceneFrame, history: Sequence[SceneFrame | None], config: RasterConfig
) -> list[SceneFrame | None]:
    """``[frame, *history]`` padded with None (not observed) to ``config``'s k + 1 frames; more history than k
    is an error (the caller asked for other frames than the raster draws)."""
    if len(history) > config.history_num_frames:
        raise ValueError(f"{len(history)} history frames for a raster of {config.history_num_frames}")
    return [frame, *history, *[None] * (config.history_num_frames - len(history))]


def render_map(
    road_map: RoadMap, matrix: np.ndarray, config: RasterConfig = DEFAULT_CONFIG, active_faces: Collection[str] = ()
) -> np.ndarray:
    """(H, W, 3) uint8 RGB map channels; ``matrix`` is ``raster_from_world`` of the ego to centre on;
    ``active_faces``: ids of the traffic-light faces that are on in this frame."""
    style = RASTER_STYLES[config.style]
    image = np.full((config.size_px, config.size_px, 3), style.background, dtype=np.uint8)
    view = _view_bounds_world(matrix, config)
    _draw_map(image, matrix, prepared_map(road_map, config.style), style, view, active_faces)
    return image


@dataclass(frozen=True)
class MapLayer:
    """The whole map drawn once, north-up, at the raster's pixel size: ``image`` (H, W, 3) uint8 and
    ``canvas_from_world`` (3x3, planner world metres -> canvas pixels)."""

    image: np.ndarray
    canvas_from_world: np.ndarray


# A map layer is the map's world bounds at the raster's pixel size; beyond this many pixels (an l5kit city
# at 0.5 m: tens of thousands a side) the map is drawn per frame instead.
MAX_MAP_LAYER_PIXELS = 4096 * 4096
_MAP_LAYER_MARGIN_PX = 4  # room for the anti-aliased lines at the map's edge
# Per map object (for as long as it lives): its layers by (geometry and style, active faces); None: too large.
_MAP_LAYERS: MapCache[dict[tuple[RasterConfig, frozenset[str]], MapLayer | None]] = MapCache()


def _draw_map_layer(road_map: RoadMap, config: RasterConfig, active_faces: frozenset[str]) -> MapLayer | None:
    prepared = prepared_map(road_map, config.style)
    parts = [b for b in (prepared.lane_bounds, prepared.crosswalk_bounds) if len(b)]
    if not parts:  # nothing to draw: drawing per frame is as cheap
        return None
    bounds = np.concatenate(parts)
    low, high = bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)
    scale = 1.0 / config.pixel_size_m
    width, height = (np.ceil((high - low) * scale).astype(int) + 2 * _MAP_LAYER_MARGIN_PX).tolist()
    if width * height > MAX_MAP_LAYER_PIXELS:
        return None
    # canvas col grows with world x, row with -y (north up), the map's top-left corner at the margin
    canvas_from_world = np.array(
        [
            [scale, 0.0, _MAP_LAYER_MARGIN_PX - low[0] * scale],
            [0.0, -scale, _MAP_LAYER_MARGIN_PX + high[1] * scale],
            [0.0, 0.0, 1.0],
        ]
    )
    style = RASTER_STYLES[config.style]
    image = np.full((height, width, 3), style.background, dtype=np.uint8)
    everything = np.array([[-np.inf, -np.inf], [np.inf, np.inf]])
    _draw_map(image, canvas_from_world, prepared, style, everything, active_faces)
    return MapLayer(image, canvas_from_world)


def map_layer(
    road_map: RoadMap, config: RasterConfig = DEFAULT_CONFIG, active_faces: Collection[str] = ()
) -> MapLayer | None:
    """The map drawn once per (map object, geometry, style, active faces); None when it would be too large."""
    key = (config, frozenset(active_faces))
    layers = _MAP_LAYERS.get(road_map, dict)
    if key not in layers:  # two threads may both draw it once; either result is the same picture
        layers[key] = _draw_map_layer(road_map, config, key[1])
    return layers[key]


def cut_map(layer: MapLayer, matrix: np.ndarray, config: RasterConfig = DEFAULT_CONFIG) -> np.ndarray:
    """(H, W, 3) uint8 map channels cut out of ``layer`` for ``matrix`` (``raster_from_world`` of the ego):
    one bilinear warp instead of drawing. Pixels differ from ``render_map``'s where the rotation resamples
    the anti-aliased lines (tests/test_raster.py bounds by how much)."""
    raster_from_canvas = matrix @ np.linalg.inv(layer.canvas_from_world)
    size = config.size_px
    background = RASTER_STYLES[config.style].background
    return cv2.warpAffine(
        layer.image,
        raster_from_canvas[:2],
        (size, size),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(background, background, background),
    )


def present_channels(raster: np.ndarray) -> np.ndarray:
    """The (H, W, 5) ``CHANNEL_NAMES`` view of an (H, W, 2 (k + 1) + 3) raster: the current frame's agents and ego
    and the map, i.e. the history-0 raster of the same frame (what the recording shows)."""
    boxes = raster.shape[-1] - 3
    if boxes < 2 or boxes % 2:
        raise ValueError(f"raster must be (H, W, 2 (k + 1) + 3), got {raster.shape}")
    return raster[..., [0, boxes // 2, boxes, boxes + 1, boxes + 2]]


def rasterize(
    frame: SceneFrame,
    road_map: RoadMap,
    config: RasterConfig = DEFAULT_CONFIG,
    active_faces: Collection[str] = (),
    cut_from_layer: bool = False,
    history: Sequence[SceneFrame | None] = (),
) -> np.ndarray:
    """(H, W, C) float32 raster in [0, 1] of ``frame`` centred on its ego, channels ``config.channel_names``
    (history 0: ``CHANNEL_NAMES``); ``history``: the past frames the config draws, newest first (None: not
    observed; see the module docstring); ``active_faces``: ids of the frame's active traffic-light faces (lanes
    they control change colour; the current frame's, as l5kit draws them).
    ``cut_from_layer``: the map channels are cut out of the map drawn once (``map_layer``, ``cut_map``: what the
    server does every step of an episode) instead of drawn for this frame; within the tested tolerance."""
    matrix = raster_from_world(np.asarray(frame.ego_xy_m, dtype=np.float64)[:2], frame.ego_yaw_rad, config)
    size = config.size_px
    layer = map_layer(road_map, config, active_faces) if cut_from_layer else None
    rgb = render_map(road_map, matrix, config, active_faces) if layer is None else cut_map(layer, matrix, config)
    # Writing the uint8 layers into one preallocated float image is the cheapest conversion (~0.25 ms);
    # dividing (not multiplying by 1/255) gives l5kit's float values to the last bit.
    boxes = 2 * (config.history_num_frames + 1)
    image = np.empty((size, size, boxes + 3), dtype=np.float32)
    image[..., :boxes] = render_boxes(frame, matrix, config, history)
    image[..., boxes:] = rgb
    image /= np.float32(255.0)
    return image
