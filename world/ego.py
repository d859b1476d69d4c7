"""The ego vehicle's motion model behind one small interface, so the kinematic model here can be
swapped for ``dynamics``' force-driven one without touching the world.

State is ``dynamics.VehicleState``, world frame: (x_m, y_m) the centre of the ego's box, yaw CCW from +x.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Protocol

import numpy as np

from bridge.convert import trajectory_array
from dynamics.controller import ControllerGains
from dynamics.dynamic import DynamicBicycle
from dynamics.forces import GRAVITY_MPS2
from dynamics.state import VehicleState
from model.scene import wrap_angle
from unity_protocol.messages import Action, Environment, VehicleParams


def position_m(state: VehicleState) -> np.ndarray:
    """(2,) world-frame centre of the ego's box."""
    return np.array([state.x_m, state.y_m])


def velocity_mps(state: VehicleState) -> np.ndarray:
    """(2,) world-frame velocity, including any sideways slip."""
    return np.array(state.velocity_world_mps())


class EgoModel(Protocol):
    def step(self, state: VehicleState, action: Action, environment: Environment, dt_s: float) -> VehicleState: ...


def planned_speed_mps(plan_ego: np.ndarray, dt_s: float) -> float:
    """Speed the plan has at its first waypoint (t = dt): arc length to the second waypoint over 2 dt
    (a central difference, exact for constant-acceleration plans)."""
    return float(planned_speeds_mps(plan_ego[None], np.array([dt_s]))[0])


def planned_speeds_mps(plans_ego: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """(K,) ``planned_speed_mps`` of K plans (K, T, >= 2) with their waypoint spacings ``dt_s`` (K,)."""
    points = np.concatenate([np.zeros((len(plans_ego), 1, 2)), plans_ego[:, :2, :2]], axis=1)
    return np.sum(np.linalg.norm(np.diff(points, axis=1), axis=2), axis=1) / (2.0 * dt_s)


@dataclass(frozen=True)
class EgoArrays:
    """The ``VehicleState`` fields of K egos as (K,) arrays, so that a pool of worlds steps them together."""

    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    lateral_velocity_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    steering_rad: np.ndarray

    @classmethod
    def of(cls, states: Sequence[VehicleState]) -> "EgoArrays":
        return cls(*(np.array([getattr(s, f.name) for s in states], dtype=np.float64) for f in fields(cls)))

    def state(self, index: int) -> VehicleState:
        return VehicleState(*(float(getattr(self, f.name)[index]) for f in fields(self)))

    def take(self, index: np.ndarray) -> "EgoArrays":
        return EgoArrays(*(getattr(self, f.name)[index] for f in fields(self)))

    def put(self, index: np.ndarray, other: "EgoArrays") -> None:
        """Write ``other``'s egos at ``index`` (in place)."""
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(other, f.name)

    def position_m(self) -> np.ndarray:
        """(K, 2) ``position_m`` of every ego."""
        return np.stack([self.x_m, self.y_m], axis=1)

    def velocity_mps(self) -> np.ndarray:
        """(K, 2) ``velocity_mps`` of every ego (np.cos and np.sin give libm's values here, to the bit)."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        v, lateral = self.speed_mps, self.lateral_velocity_mps
        return np.stack([v * c - lateral * s, v * s + lateral * c], axis=1)


def _libm(function: Callable[..., float], arguments: int) -> Callable[..., np.ndarray]:
    """A ``math`` function element by element. numpy's SIMD tan, arctan, arctan2 and power differ from libm's in
    the last bit now and then (cos, sin, sqrt do not), and the scalar ego these arrays replaced used libm: the
    same numbers keep every episode's outcome what it was, in a pool or alone."""
    ufunc = np.frompyfunc(function, arguments, 1)
    return lambda *args: np.asarray(ufunc(*args), dtype=np.float64)


_tan, _atan, _atan2, _pow = _libm(math.tan, 1), _libm(math.atan, 1), _libm(math.atan2, 2), _libm(math.pow, 2)


def _first_max(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Python's ``max(a, b)`` element by element (``a`` on ties, so signed zeros come out as the scalars did)."""
    return np.where(np.greater(b, a), b, a)


def _first_min(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Python's ``min(a, b)`` element by element."""
    return np.where(np.less(b, a), b, a)


def _clamp(value: np.ndarray, limit: float) -> np.ndarray:
    """``min(max(value, -limit), limit)``."""
    return _first_min(_first_max(value, -limit), limit)


def _circle_exit(px: np.ndarray, py: np.ndarray, dx: np.ndarray, dy: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """``dynamics.controller._circle_exit`` element by element: largest t with |p + t d| = radius."""
    a = dx * dx + dy * dy
    b = 2.0 * (px * dx + py * dy)
    c = (px * px + py * py) - radius * radius
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(a == 0.0, 0.0, (-b + np.sqrt(_first_max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a))


def _lookahead_points(
    x: np.ndarray, y: np.ndarray, last_yaw: np.ndarray, origin: tuple[float, float], distance_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``dynamics.controller.lookahead_point`` of K plans at once: ``x``, ``y`` (K, T) ego-frame waypoints,
    ``last_yaw`` (K,) the last one's heading, ``distance_m`` (K,); the same operations on the same numbers."""
    cx, cy = origin
    rows = np.arange(len(x))
    reached = np.sqrt((x - cx) * (x - cx) + (y - cy) * (y - cy)) >= distance_m[:, None]
    found = reached.any(axis=1)
    first = np.argmax(reached, axis=1)  # the first waypoint at the distance; 0 where none is
    before = np.where(found, first - 1, x.shape[1] - 1)  # the point the path leaves the circle after
    sx = np.where(before >= 0, x[rows, before], 0.0)
    sy = np.where(before >= 0, y[rows, before], 0.0)
    dx = np.where(found, x[rows, first] - sx, np.cos(last_yaw))
    dy = np.where(found, y[rows, first] - sy, np.sin(last_yaw))
    t = _circle_exit(sx - cx, sy - cy, dx, dy, distance_m)
    return sx + t * dx, sy + t * dy


def kinematic_ego_step(
    state: EgoArrays,
    plans_world: np.ndarray,
    plan_dt_s: np.ndarray,
    vehicle: VehicleParams,
    gains: ControllerGains,
    dt_s: float,
) -> EgoArrays:
    """``KinematicEgo.step`` of K egos at once: ``plans_world`` (K, T, 3) their actions' world-frame trajectories,
    ``plan_dt_s`` (K,) the actions' waypoint spacing. Element for element the scalar model's operations
    (``pure_pursuit``, ``rate_limited_steering``, ``kinematic_bicycle_step``), so a pool's egos and a lone
    world's drive to the bit alike."""
    v = vehicle
    c, s = np.cos(state.yaw_rad)[:, None], np.sin(state.yaw_rad)[:, None]
    d = plans_world[:, :, :2] - state.position_m()[:, None, :]
    x, y = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]  # world_to_ego
    yaw = wrap_angle(plans_world[:, :, 2] - state.yaw_rad[:, None])
    max_brake = min(v.max_brake_force_n / v.mass_kg, v.tyre_friction * GRAVITY_MPS2)
    planned = planned_speeds_mps(np.stack([x, y], axis=2), plan_dt_s)
    accel = np.clip((planned - state.speed_mps) / dt_s, -max_brake, v.max_drive_force_n / v.mass_kg)
    # pure pursuit from the rear axle, towards the look-ahead point, along the rear axle's velocity
    distance = _first_max(gains.min_lookahead_m, gains.lookahead_time_s * state.speed_mps)
    b = v.cg_to_rear_axle_m
    px, py = _lookahead_points(x, y, yaw[:, -1], (-b, 0.0), distance)
    slip = _atan2(state.lateral_velocity_mps - b * state.yaw_rate_radps, _first_max(state.speed_mps, 1e-3))
    lateral_to_velocity = -np.sin(slip) * (px + b) + np.cos(slip) * py
    curvature = 2.0 * lateral_to_velocity / _pow(distance, 2.0)
    wanted = _clamp(_atan(v.wheelbase_m * curvature), v.max_steer_rad)
    # the steering actuator's rate limit, then the kinematic bicycle
    max_change = v.max_steer_rate_radps * dt_s
    steering = _clamp(
        state.steering_rad + _clamp(_clamp(wanted, v.max_steer_rad) - state.steering_rad, max_change), v.max_steer_rad
    )
    speed_next = _first_max(state.speed_mps + accel * dt_s, 0.0)
    speed_mean = 0.5 * (state.speed_mps + speed_next)
    tan_delta = _tan(steering)
    lateral_mean, yaw_rate_mean = speed_mean * b / v.wheelbase_m * tan_delta, speed_mean * tan_delta / v.wheelbase_m
    yaw_mid = state.yaw_rad + 0.5 * yaw_rate_mean * dt_s
    c_mid, s_mid = np.cos(yaw_mid), np.sin(yaw_mid)
    return EgoArrays(
        x_m=state.x_m + (speed_mean * c_mid - lateral_mean * s_mid) * dt_s,
        y_m=state.y_m + (speed_mean * s_mid + lateral_mean * c_mid) * dt_s,
        yaw_rad=state.yaw_rad + yaw_rate_mean * dt_s,
        speed_mps=speed_next,
        lateral_velocity_mps=speed_next * b / v.wheelbase_m * tan_delta,
        yaw_rate_radps=speed_next * tan_delta / v.wheelbase_m,
        steering_rad=steering,
    )


@dataclass(frozen=True)
class KinematicEgo:
    """``dynamics``' kinematic bicycle following the action's world-frame trajectory: the speed the plan
    asks for (acceleration limited by drive force, brakes and tyre friction) and the server controller's
    pure-pursuit steering with its look-ahead ``gains`` (limited in angle and rate). The action's controls
    and the environment are ignored. One ego of ``kinematic_ego_step``, which a pool of worlds steps in one go."""

    vehicle: VehicleParams
    gains: ControllerGains = field(default_factory=ControllerGains)

    def step(self, state: VehicleState, action: Action, environment: Environment, dt_s: float) -> VehicleState:
        plan = trajectory_array(action.trajectory_world)[None]
        ego = kinematic_ego_step(EgoArrays.of([state]), plan, np.array([action.dt_s]), self.vehicle, self.gains, dt_s)
        return ego.state(0)


@dataclass(frozen=True)
class DynamicEgo:
    """``dynamics.DynamicBicycle`` under the action's controls (drive and brake force, steering), with the
    scenario's wind and grade: the server's controller, not the world, decides how to follow the plan."""

    vehicle: VehicleParams
    model: DynamicBicycle = field(default_factory=DynamicBicycle)

    def step(self, state: VehicleState, action: Action, environment: Environment, dt_s: float) -> VehicleState:
        return self.model.step(state, action.controls, self.vehicle, environment, dt_s)


EGO_MODELS: dict[str, type[KinematicEgo] | type[DynamicEgo]] = {"kinematic": KinematicEgo, "dynamic": DynamicEgo}
