"""Kinematic models: no forces, the inputs are accelerations and angles.

Both integrate over dt with midpoint values (second order) and never let the speed go negative.
"""

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np

from dynamics.forces import kinematic_lateral
from dynamics.state import VehicleState
from unity_protocol.messages import VehicleParams

if TYPE_CHECKING:  # torch is the caller's (dynamics.kinematic_torch); this module runs without it
    import torch

T = TypeVar("T", float, np.ndarray, "torch.Tensor")
T_co = TypeVar("T_co", float, np.ndarray, "torch.Tensor", covariant=True)


class UnicyclePose(Protocol[T_co]):
    """What a unicycle step reads of a state (``VehicleState``, ``UnicycleTensors``): metres, radians, m/s."""

    @property
    def x_m(self) -> T_co: ...
    @property
    def y_m(self) -> T_co: ...
    @property
    def yaw_rad(self) -> T_co: ...
    @property
    def speed_mps(self) -> T_co: ...


def unicycle_update(
    state: UnicyclePose[T],
    acceleration_mps2: T,
    yaw_rate_radps: T,
    dt_s: float,
    cos: Callable[[T], T],
    sin: Callable[[T], T],
    clamp_speed: Callable[[T], T],
) -> tuple[T, T, T, T]:
    """One unicycle step on any numbers with arithmetic (floats, numpy arrays, torch tensors); ``cos``,
    ``sin`` and ``clamp_speed`` (at zero) come from the caller's library. Returns x, y, yaw, speed."""
    speed_next = clamp_speed(state.speed_mps + acceleration_mps2 * dt_s)
    speed_mean = 0.5 * (state.speed_mps + speed_next)
    yaw_mid = state.yaw_rad + 0.5 * yaw_rate_radps * dt_s
    return (
        state.x_m + speed_mean * cos(yaw_mid) * dt_s,
        state.y_m + speed_mean * sin(yaw_mid) * dt_s,
        state.yaw_rad + yaw_rate_radps * dt_s,
        speed_next,
    )


def unicycle_step(state: VehicleState, acceleration_mps2: float, yaw_rate_radps: float, dt_s: float) -> VehicleState:
    """The point-mass (unicycle) kinematic model, our reading of the paper's kinematic model:
    dx/dt = v cos(yaw), dy/dt = v sin(yaw), dyaw/dt = omega, dv/dt = a. No side slip.
    (``dynamics.kinematic_torch.unicycle_step_torch`` is the same model on batched torch tensors.)"""
    x, y, yaw, speed = unicycle_update(
        state, acceleration_mps2, yaw_rate_radps, dt_s, math.cos, math.sin, lambda v: max(v, 0.0)
    )
    return VehicleState(
        x_m=x, y_m=y, yaw_rad=yaw, speed_mps=speed, yaw_rate_radps=yaw_rate_radps, steering_rad=state.steering_rad
    )


def kinematic_bicycle_step(
    state: VehicleState, acceleration_mps2: float, steering_rad: float, params: VehicleParams, dt_s: float
) -> VehicleState:
    """Kinematic bicycle about the CG: the wheels roll without slip, so the rear axle moves along
    the heading and the CG slips sideways by tan(beta) = (b / L) tan(delta). The steering is clamped
    to +-max_steer (taken as reached at once: this model has no actuator dynamics)."""
    steering = min(max(steering_rad, -params.max_steer_rad), params.max_steer_rad)
    speed_next = max(state.speed_mps + acceleration_mps2 * dt_s, 0.0)
    speed_mean = 0.5 * (state.speed_mps + speed_next)
    lateral_mean, yaw_rate_mean = kinematic_lateral(speed_mean, steering, params)
    yaw_mid = state.yaw_rad + 0.5 * yaw_rate_mean * dt_s
    c, s = math.cos(yaw_mid), math.sin(yaw_mid)
    lateral_next, yaw_rate_next = kinematic_lateral(speed_next, steering, params)
    return VehicleState(
        x_m=state.x_m + (speed_mean * c - lateral_mean * s) * dt_s,
        y_m=state.y_m + (speed_mean * s + lateral_mean * c) * dt_s,
        yaw_rad=state.yaw_rad + yaw_rate_mean * dt_s,
        speed_mps=speed_next,
        lateral_velocity_mps=lateral_next,
        yaw_rate_radps=yaw_rate_next,
        steering_rad=steering,
    )
