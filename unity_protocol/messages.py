"""The messages of the protocol (pydantic v2). Units are in field names: _m metres, _rad radians,
_s seconds, _mps metres per second, _n newtons, _kg kilograms, _px pixels.

Frames: "world" = the planner's world frame (right-handed, x forward at the origin, y left, z up);
"ego" = the same axes attached to the ego's rear-axle-free centre (x along its heading).

Every number has a bound (what a sane world can send), and nothing is coerced: ``true`` or ``"1.0"``
where a number belongs is refused, as is a field the schema does not know (see ``WireModel``).
"""

from enum import Enum
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    StringConstraints,
    ValidationInfo,
    field_validator,
    model_validator,
)

from unity_protocol.arrays import Float32Array, Float64Array, Int32Array, UInt8Array
from unity_protocol.errors import ErrorCode
from unity_protocol.keys import validate_world_id
from unity_protocol.version import PROTOCOL_VERSION, VERSION_PATTERN

TRAJECTORY_STEPS = 12
TRAJECTORY_DT_S = 0.1
RASTER_SHAPE = (224, 224, 5)

MAX_COORDINATE_M = 1e6  # 1000 km from the world origin: beyond that float32 rasters and float64 poses lose metres
MAX_SPEED_MPS = 200.0
MAX_ANGLE_RAD = 1e3  # yaw is not wrapped on the wire, but 160 turns is no heading
MAX_RATE_RADPS = 100.0
MAX_INT32 = 2**31 - 1  # steps, episode ids, track ids: what C#'s int holds
MAX_SIM_TIME_S = 1e7
MAX_TEXT = 256
MAX_POLYLINE_POINTS = 10_000
MAX_MAP_ELEMENTS = 10_000


# FiniteFloat's bounds go on each field (a bound inside this alias would override the field's own: pydantic
# applies the last); the aliases below carry their own. Spelled out, not made by a function: a type checker
# only reads an alias that is written as a type.
FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Metres = Annotated[float, Strict(), Field(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M, allow_inf_nan=False)]
Speed = Annotated[float, Strict(), Field(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS, allow_inf_nan=False)]
Angle = Annotated[float, Strict(), Field(ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD, allow_inf_nan=False)]
Rate = Annotated[float, Strict(), Field(ge=-MAX_RATE_RADPS, le=MAX_RATE_RADPS, allow_inf_nan=False)]
DistortionCoefficient = Annotated[float, Strict(), Field(ge=-1e3, le=1e3, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=0, le=MAX_INT32)]
Seed = Annotated[int, Field(ge=-(2**63), le=2**63 - 1)]
MapHash = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{32}$")]
"""A map's content digest (``unity_protocol.codec.map_content_hash``): 32 lowercase hex digits."""
Text = Annotated[str, StringConstraints(max_length=MAX_TEXT)]
Name = Annotated[str, StringConstraints(min_length=1, max_length=64)]
WorldId = Annotated[str, AfterValidator(lambda value: validate_world_id(value) or value)]
Version = Annotated[str, StringConstraints(pattern=VERSION_PATTERN)]
# JSON has no tuples and no enums: these two containers take JSON's list and string, their contents stay strict
Point2 = Annotated[tuple[Metres, Metres], Strict(False)]
Point3 = Annotated[tuple[Metres, Metres, Metres], Strict(False)]

_E = TypeVar("_E", bound=Enum)
Lax = Annotated[_E, Strict(False)]
"""An enum field that takes JSON's string (strict mode would want the enum member itself)."""


IGNORE_UNKNOWN_FIELDS = "ignore_unknown_fields"
"""Validation-context flag the codec sets for a newer minor version's sender, whose optional fields we cannot know."""


class WireModel(BaseModel):
    """Common settings: strict types (no coercion), NaN/inf refused, and unknown fields refused (a typo must not
    pass silently) unless the sender speaks a newer minor version (see ``unity_protocol.version``)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, arbitrary_types_allowed=True)

    @model_validator(mode="before")
    @classmethod
    def _drop_unknown_fields_of_newer_minor(cls, data: Any, info: ValidationInfo) -> Any:
        if isinstance(data, dict) and info.context and info.context.get(IGNORE_UNKNOWN_FIELDS):
            return {key: value for key, value in data.items() if key in cls.model_fields}
        return data


class Message(WireModel):
    """A top-level message: carries its type tag and the sender's protocol version (required on the wire;
    defaults to ours when a message is built in Python)."""

    protocol_version: Version = PROTOCOL_VERSION
    kind: str  # each message type narrows it to its Literal tag


class AgentLabel(str, Enum):
    CAR = "car"
    TRUCK = "truck"
    CYCLIST = "cyclist"
    PEDESTRIAN = "pedestrian"
    UNKNOWN = "unknown"


class CollisionType(str, Enum):
    """l5kit's rule: the side of the ego box with the longest overlap with the other box decides."""

    FRONT = "front"
    SIDE = "side"
    REAR = "rear"


class VehicleParams(WireModel):
    """Physical parameters of a vehicle, announced by the world; the controller and the dynamic model use them."""

    mass_kg: FiniteFloat = Field(1500.0, gt=0, le=1e5)
    length_m: FiniteFloat = Field(4.5, gt=0, le=50)
    width_m: FiniteFloat = Field(1.9, gt=0, le=10)
    wheelbase_m: FiniteFloat = Field(2.8, gt=0, le=30)
    cg_to_rear_axle_m: FiniteFloat = Field(1.4, ge=0, le=30, description="centre of gravity to rear axle")
    drag_coefficient: FiniteFloat = Field(0.30, ge=0, le=10, description="aerodynamic Cd, dimensionless")
    frontal_area_m2: FiniteFloat = Field(2.2, ge=0, le=100)
    rolling_resistance: FiniteFloat = Field(0.012, ge=0, le=1, description="mu_r, dimensionless")
    tyre_friction: FiniteFloat = Field(0.9, gt=0, le=5, description="peak tyre-road friction mu")
    max_steer_rad: FiniteFloat = Field(0.6, gt=0, le=1.5)
    max_steer_rate_radps: FiniteFloat = Field(1.2, gt=0, le=MAX_RATE_RADPS)
    max_drive_force_n: FiniteFloat = Field(6000.0, ge=0, le=1e7)
    max_brake_force_n: FiniteFloat = Field(13000.0, ge=0, le=1e7)
    air_density_kgpm3: FiniteFloat = Field(1.225, gt=0, le=10)


class Environment(WireModel):
    """Conditions at the ego this step: wind (world frame) and road grade (positive uphill)."""

    wind_x_mps: Speed = 0.0
    wind_y_mps: Speed = 0.0
    road_grade_rad: FiniteFloat = Field(0.0, ge=-0.5, le=0.5)


class EgoState(WireModel):
    """Ego pose and motion in the world frame; (x_m, y_m) is the centre of the ego's box."""

    x_m: Metres
    y_m: Metres
    z_m: Metres = 0.0
    yaw_rad: Angle
    vx_mps: Speed = Field(description="velocity, world frame x")
    vy_mps: Speed = Field(description="velocity, world frame y")
    yaw_rate_radps: Rate = 0.0
    steering_rad: Angle = 0.0
    length_m: FiniteFloat = Field(4.5, gt=0, le=50)
    width_m: FiniteFloat = Field(1.9, gt=0, le=10)


class AgentBox(WireModel):
    """Another road user as an oriented box in the world frame."""

    track_id: Count
    x_m: Metres
    y_m: Metres
    yaw_rad: Angle
    length_m: FiniteFloat = Field(gt=0, le=50)
    width_m: FiniteFloat = Field(gt=0, le=10)
    vx_mps: Speed = 0.0
    vy_mps: Speed = 0.0
    label: Lax[AgentLabel] = AgentLabel.CAR


class CameraIntrinsics(WireModel):
    """Pinhole intrinsics in pixels, OpenCV convention (x right, y down, z forward), distortion k1 k2 p1 p2 k3."""

    fx_px: FiniteFloat = Field(gt=0, le=1e6)
    fy_px: FiniteFloat = Field(gt=0, le=1e6)
    cx_px: FiniteFloat = Field(ge=-1e6, le=1e6)
    cy_px: FiniteFloat = Field(ge=-1e6, le=1e6)
    width_px: int = Field(gt=0, le=16384)
    height_px: int = Field(gt=0, le=16384)
    distortion: list[DistortionCoefficient] = Field(default_factory=lambda: [0.0] * 5, max_length=8)


class CameraPose(WireModel):
    """Extrinsics as the BCSSN paper writes them: X_world = R X_camera + T (world = planner world frame)."""

    rotation: Annotated[tuple[Point3, Point3, Point3], Strict(False)] = Field(
        description="R, 3x3 row-major, camera -> world"
    )
    translation_m: Point3 = Field(description="T, camera centre in world")


class PixelDetection(WireModel):
    """A detected road user in a camera image: its class and the pixel of its ground-contact point,
    defined as the point on the ground (z = 0) under the centre of its box."""

    u_px: FiniteFloat = Field(ge=-1e6, le=1e6)
    v_px: FiniteFloat = Field(ge=-1e6, le=1e6)
    label: Lax[AgentLabel] = AgentLabel.CAR
    track_id: Count = 0
    length_m: FiniteFloat = Field(4.5, gt=0, le=50)
    width_m: FiniteFloat = Field(1.9, gt=0, le=10)
    yaw_rad: Angle = Field(0.0, description="heading estimate in the world frame")
    score: FiniteFloat = Field(1.0, ge=0, le=1)


class CameraFrame(WireModel):
    """One camera's view this step: calibration, pose, optional image, detections."""

    camera_id: Name = "front"
    intrinsics: CameraIntrinsics
    pose: CameraPose
    image: UInt8Array | None = Field(
        None, description="H x W x 3 RGB, uint8, any resolution (recorded, not planned on)"
    )
    detections: list[PixelDetection] = Field(default_factory=list, max_length=512)

    @field_validator("image")
    @classmethod
    def _image_is_rgb(cls, image: np.ndarray | None) -> np.ndarray | None:
        # any resolution: the image is recorded for people to look at; detections are in the intrinsics' pixel grid
        if image is not None and (image.ndim != 3 or image.shape[2] != 3 or 0 in image.shape):
            raise ValueError(f"image must be H x W x 3 RGB, got shape {tuple(image.shape)}")
        return image


class CollisionEvent(WireModel):
    """A collision the world detected (first contact with that agent in this episode)."""

    track_id: Count
    type: Lax[CollisionType]
    sim_time_s: FiniteFloat = Field(ge=0, le=MAX_SIM_TIME_S)


class Observation(Message):
    """World -> server, one step. Agents are privileged ground truth unless the server plans on the camera."""

    kind: Literal["observation"] = "observation"
    world_id: WorldId
    episode_id: Count
    step: Count
    sim_time_s: FiniteFloat = Field(ge=0, le=MAX_SIM_TIME_S)
    ego: EgoState
    agents: list[AgentBox] = Field(default_factory=list, max_length=512)
    environment: Environment = Field(default_factory=Environment)
    raster: Float32Array | None = Field(None, description="optional pre-rendered 224 x 224 x 5 raster in [0, 1]")
    camera: CameraFrame | None = None
    collisions: list[CollisionEvent] = Field(
        default_factory=list, max_length=512, description="collisions that began this step"
    )

    @field_validator("raster")
    @classmethod
    def _raster_shape(cls, raster: np.ndarray | None) -> np.ndarray | None:
        if raster is None:
            return None
        if tuple(raster.shape) != RASTER_SHAPE:
            raise ValueError(f"raster must have shape {RASTER_SHAPE}, got {tuple(raster.shape)}")
        if raster.min() < 0.0 or raster.max() > 1.0:
            raise ValueError("raster values must lie in [0, 1]")
        return raster


class Lane(WireModel):
    """A lane: centreline and boundaries as polylines (world frame), and the lanes it leads to."""

    lane_id: Name
    centerline: list[Point2] = Field(min_length=2, max_length=MAX_POLYLINE_POINTS)
    left_boundary: list[Point2] = Field(min_length=2, max_length=MAX_POLYLINE_POINTS)
    right_boundary: list[Point2] = Field(min_length=2, max_length=MAX_POLYLINE_POINTS)
    successors: list[Name] = Field(default_factory=list, max_length=64)
    speed_limit_mps: FiniteFloat = Field(13.9, gt=0, le=MAX_SPEED_MPS)


class MapMessage(Message):
    """World -> server: the road map of an episode, sent once per episode (or when the server asks)."""

    kind: Literal["map"] = "map"
    world_id: WorldId
    episode_id: Count
    lanes: list[Lane] = Field(default_factory=list, max_length=MAX_MAP_ELEMENTS)
    crosswalks: list[Annotated[list[Point2], Field(max_length=MAX_POLYLINE_POINTS)]] = Field(
        default_factory=list, max_length=MAX_MAP_ELEMENTS, description="polygons, world frame"
    )
    route: list[Name] = Field(
        default_factory=list, max_length=MAX_MAP_ELEMENTS, description="lane ids the ego is meant to follow, in order"
    )
    scenario: Text | None = Field(
        None, description="the episode's scenario name, when the world has one (for recordings)"
    )
    seed: Seed | None = Field(None, description="the episode's random seed, when the world has one")
    map_hash: MapHash | None = Field(
        None,
        description="since 1.2, to a server with the map-reuse capability: the digest of this map's lanes, "
        "crosswalks and route (unity_protocol.codec.map_content_hash); the server keeps the map under it for "
        "this world, so that a later episode can send same_map_as instead of the map",
    )
    same_map_as: MapHash | None = Field(
        None,
        description="since 1.2, to a server with the map-reuse capability: this episode's map is the one this "
        "world sent with this map_hash; lanes, crosswalks and route are then empty. A server that no longer has "
        "it refuses with no_map (field same_map_as), and the world sends the whole map",
    )

    @model_validator(mode="after")
    def _reference_or_content(self) -> "MapMessage":
        if self.same_map_as is not None and (self.lanes or self.crosswalks or self.route or self.map_hash):
            raise ValueError("a map with same_map_as carries no lanes, crosswalks, route or map_hash")
        return self


class WorldHello(Message):
    """World -> server: who the world is, how it steps, and the ego vehicle it drives."""

    kind: Literal["hello"] = "hello"
    world_id: WorldId
    world_name: Text = "unnamed"
    mode: Literal["lockstep", "streaming"] = "lockstep"
    vehicle: VehicleParams = Field(default_factory=VehicleParams)
    perception: Literal["privileged", "camera"] = Field(
        "privileged", description="camera: the server plans on the camera's pixel detections"
    )
    instance_id: Name | None = Field(
        None,
        description="random per connection (since 1.1): a hello with the same instance id re-announces the "
        "world; another instance id while the first one's liveliness token is held is refused (world_exists)",
    )
    pool_id: WorldId | None = Field(
        None,
        description="since 1.4: the pool that steps this world, whose ObservationBatch may then carry its steps "
        "(on bcssn/v1/world/{pool_id}/server/{server_id}/batch); a batch from any other pool is refused for it",
    )


class ServerInfo(Message):
    """Server -> world: the answer to ``server/info``."""

    kind: Literal["server_info"] = "server_info"
    server_id: WorldId
    planner: Text
    capabilities: list[Name] = Field(default_factory=list, max_length=64)
    max_message_bytes: int = Field(gt=0, le=2**31)
    worlds: Count = Field(
        0, description="worlds this server serves now (its load); 0, meaning nothing, without the capability 'load'"
    )


class Waypoint(WireModel):
    x_m: Metres
    y_m: Metres
    yaw_rad: Angle


class Controls(WireModel):
    """Actuation for the world's vehicle. Forces at the contact patch; steering at the front wheels (left +)."""

    drive_force_n: FiniteFloat = Field(ge=0, le=1e7)
    brake_force_n: FiniteFloat = Field(ge=0, le=1e7)
    steering_rad: Angle


class SafetyVerdict(WireModel):
    """What a safety layer did with the planner's plan (since 1.1): passed it, or replaced it by its fallback."""

    action: Literal["passed", "replaced"]
    reason: Text = Field(description="ok, collision, or infeasible: the limit the plan exceeded")
    ttc_s: FiniteFloat | None = Field(None, ge=0, le=1e3, description="predicted time to collision of the plan")


class Action(Message):
    """Server -> world: the planned trajectory (12 waypoints, 0.1 s apart) and the controls to follow it."""

    kind: Literal["action"] = "action"
    world_id: WorldId
    episode_id: Count
    step: Count
    dt_s: FiniteFloat = Field(TRAJECTORY_DT_S, gt=0, le=10)
    trajectory_ego: list[Waypoint] = Field(min_length=TRAJECTORY_STEPS, max_length=TRAJECTORY_STEPS)
    trajectory_world: list[Waypoint] = Field(min_length=TRAJECTORY_STEPS, max_length=TRAJECTORY_STEPS)
    controls: Controls
    planner_latency_ms: FiniteFloat = Field(ge=0, le=1e7)
    safety: SafetyVerdict | None = Field(None, description="set when the server runs a safety layer (since 1.1)")


class EpisodeEnd(Message):
    """World -> server: an episode finished; the world's own metrics for it."""

    kind: Literal["episode_end"] = "episode_end"
    world_id: WorldId
    episode_id: Count
    scenario: Text
    seed: Seed
    steps: Count
    miles: FiniteFloat = Field(ge=0, le=1e6)
    collisions: dict[Lax[CollisionType], Count] = Field(default_factory=dict)


class ErrorMessage(Message):
    """Server -> world: a refused message, what was wrong and where."""

    kind: Literal["error"] = "error"
    world_id: str = Field(max_length=MAX_TEXT, description="the refused world's id, or 'unknown' when unreadable")
    code: Lax[ErrorCode]
    message: Annotated[str, StringConstraints(max_length=1024)]
    field: Text | None = None
    key: Text | None = Field(None, description="the key expression the refused message came on (since 1.1)")
    episode_id: Count | None = Field(None, description="the refused message's episode, when readable (since 1.1)")
    step: Count | None = Field(None, description="the refused message's step, when readable")


# --- pools (since 1.4): one message per pool step -----------------------------------------------------------------
# A world process stepping K worlds sends their K observations as one ObservationBatch (a query on its pool's key)
# and gets one ActionBatch back. The agents of all K worlds travel as columns (arrays), not as JSON objects, so
# neither side makes an object per agent. The batch messages are not in AnyMessage: the server decodes a batch
# world by world (unity_protocol.codec.decode_observation_batch), so that one malformed world is refused alone.

POOL_BATCH_CAPABILITY = "pool-batch"
"""A server that lists it takes ObservationBatch queries on its pools' batch keys."""
MAX_BATCH_WORLDS = 256
"""Worlds in one batch (a run has at most 256 worlds)."""
MAX_AGENTS = 512
"""Agents of one world (in one observation, or one world of a batch)."""
AGENT_COLUMNS: tuple[tuple[str, float, float], ...] = (
    ("x_m", -MAX_COORDINATE_M, MAX_COORDINATE_M),
    ("y_m", -MAX_COORDINATE_M, MAX_COORDINATE_M),
    ("yaw_rad", -MAX_ANGLE_RAD, MAX_ANGLE_RAD),
    ("length_m", 0.0, 50.0),  # lengths and widths are > 0 (AgentBox's gt=0): the lower bound is exclusive
    ("width_m", 0.0, 10.0),
    ("vx_mps", -MAX_SPEED_MPS, MAX_SPEED_MPS),
    ("vy_mps", -MAX_SPEED_MPS, MAX_SPEED_MPS),
)
"""The columns of ``ObservationBatch.agent_boxes``, in order, with AgentBox's bounds (name, low, high)."""
EXCLUSIVE_LOW_COLUMNS = ("length_m", "width_m")
AGENT_LABEL_CODES: tuple[AgentLabel, ...] = tuple(AgentLabel)
"""``ObservationBatch.agent_labels`` holds indices into this tuple (car, truck, cyclist, pedestrian, unknown)."""


class BatchObservation(WireModel):
    """One world's part of an ObservationBatch: an Observation's small fields; its ``agent_count`` agents are the
    next rows of the batch's agent columns. No raster and no camera: worlds that send those send Observations."""

    world_id: WorldId
    episode_id: Count
    step: Count
    sim_time_s: FiniteFloat = Field(ge=0, le=MAX_SIM_TIME_S)
    ego: EgoState
    environment: Environment = Field(default_factory=Environment)
    collisions: list[CollisionEvent] = Field(default_factory=list, max_length=512)
    agent_count: Count = Field(0, le=MAX_AGENTS)


class ObservationBatch(Message):
    """Pool -> server (since 1.4), one query on ``bcssn/v1/world/{pool_id}/server/{server_id}/batch``: the step of
    every world of a pool. Each world has said hello on its own keys with this ``pool_id``; a world that did not
    (or another world's) is refused alone, as is a malformed one, and the others are planned."""

    kind: Literal["observation_batch"] = "observation_batch"
    pool_id: WorldId
    worlds: list[BatchObservation] = Field(min_length=1, max_length=MAX_BATCH_WORLDS)
    agent_boxes: Float64Array = Field(
        description="(N, 7) float64: x_m, y_m, yaw_rad, length_m, width_m, vx_mps, vy_mps, world frame; the agents "
        "of worlds[0] first (agent_count rows), then worlds[1]'s, ..."
    )
    agent_track_ids: Int32Array = Field(description="(N,) int32, >= 0")
    agent_labels: UInt8Array = Field(description="(N,) uint8: 0 car, 1 truck, 2 cyclist, 3 pedestrian, 4 unknown")

    @model_validator(mode="after")
    def _columns_match_counts(self) -> "ObservationBatch":
        rows = sum(world.agent_count for world in self.worlds)
        if self.agent_boxes.shape != (rows, len(AGENT_COLUMNS)):
            raise ValueError(f"agent_boxes must be ({rows}, {len(AGENT_COLUMNS)}), got {self.agent_boxes.shape}")
        if self.agent_track_ids.shape != (rows,) or self.agent_labels.shape != (rows,):
            raise ValueError(f"agent_track_ids and agent_labels must have {rows} rows")
        return self


class BatchError(WireModel):
    """Why one world of a batch got no action (the codes of ErrorMessage)."""

    code: Lax[ErrorCode]
    message: Annotated[str, StringConstraints(max_length=1024)]
    field: Text | None = None


class BatchAction(WireModel):
    """One world's answer in an ActionBatch: planned (its rows of the batch's arrays) or refused (``error``; then
    the world id is 'unknown' and the episode and step None where the refused part did not say them readably)."""

    world_id: str = Field(max_length=MAX_TEXT)
    episode_id: Count | None = None  # a refusal omits what it could not read (the encoder leaves None out)
    step: Count | None = None
    planner_latency_ms: FiniteFloat = Field(0.0, ge=0, le=1e7)
    safety: SafetyVerdict | None = None
    error: BatchError | None = Field(None, description="set: refused, and this world has no rows in the arrays")

    @model_validator(mode="after")
    def _planned_has_ids(self) -> "BatchAction":
        if self.error is None and (self.episode_id is None or self.step is None):
            raise ValueError("a planned world's entry has its episode_id and step")
        return self


class ActionBatch(Message):
    """Server -> pool (since 1.4), the reply to an ObservationBatch: one entry per world, in the batch's order.
    The planned worlds' trajectories and controls are rows of the arrays, in the order of the entries without an
    error; every waypoint is 0.1 s (``TRAJECTORY_DT_S``) after the previous one."""

    kind: Literal["action_batch"] = "action_batch"
    pool_id: WorldId
    worlds: list[BatchAction] = Field(min_length=1, max_length=MAX_BATCH_WORLDS)
    trajectory_ego: Float64Array = Field(description="(M, 12, 3) x_m, y_m, yaw_rad, ego frame")
    trajectory_world: Float64Array = Field(description="(M, 12, 3) x_m, y_m, yaw_rad, world frame")
    controls: Float64Array = Field(description="(M, 3) drive_force_n, brake_force_n, steering_rad")

    @model_validator(mode="after")
    def _rows_match_planned(self) -> "ActionBatch":
        rows = sum(world.error is None for world in self.worlds)
        shapes = (self.trajectory_ego.shape, self.trajectory_world.shape, self.controls.shape)
        if shapes != ((rows, TRAJECTORY_STEPS, 3), (rows, TRAJECTORY_STEPS, 3), (rows, 3)):
            raise ValueError(f"{rows} planned worlds need ({rows}, 12, 3) trajectories and ({rows}, 3) controls")
        return self


AnyMessage = Annotated[
    Observation | MapMessage | WorldHello | ServerInfo | Action | EpisodeEnd | ErrorMessage,
    Field(discriminator="kind"),
]
MESSAGE_TYPES: tuple[type[Message], ...] = (
    Observation,
    MapMessage,
    WorldHello,
    ServerInfo,
    Action,
    EpisodeEnd,
    ErrorMessage,
)
