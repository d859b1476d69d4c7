"""The unicycle kinematic model of ``dynamics.kinematic`` on batched torch tensors, differentiable.

One model, two backends: ``unicycle_step`` and ``unicycle_step_torch`` both run ``unicycle_update``
(midpoint integration over dt, speed clamped at zero); tests/test_regimes.py holds them against each
other. A separate module so that importing ``dynamics`` does not import torch. Used by the Urban
Driver regime's differentiable unroll.
"""

from dataclasses import dataclass

import torch

from dynamics.kinematic import unicycle_update


@dataclass(frozen=True)
class UnicycleTensors:
    """A batch of unicycle states, each tensor (B,): planner world frame, metres, radians, m/s."""

    x_m: torch.Tensor
    y_m: torch.Tensor
    yaw_rad: torch.Tensor
    speed_mps: torch.Tensor

    def detach(self) -> "UnicycleTensors":
        return UnicycleTensors(self.x_m.detach(), self.y_m.detach(), self.yaw_rad.detach(), self.speed_mps.detach())


def unicycle_step_torch(
    state: UnicycleTensors, acceleration_mps2: torch.Tensor, yaw_rate_radps: torch.Tensor, dt_s: float
) -> UnicycleTensors:
    """``dynamics.kinematic.unicycle_step`` on (B,) tensors: dx/dt = v cos(yaw), dy/dt = v sin(yaw),
    dyaw/dt = omega, dv/dt = a. Below zero the speed is clamped (no gradient flows through the clamp)."""
    x, y, yaw, speed = unicycle_update(
        state, acceleration_mps2, yaw_rate_radps, dt_s, torch.cos, torch.sin, lambda v: torch.clamp(v, min=0.0)
    )
    return UnicycleTensors(x_m=x, y_m=y, yaw_rad=yaw, speed_mps=speed)


def planned_speed_torch(plan_ego: torch.Tensor, dt_s: float) -> torch.Tensor:
    """(B,) speed m/s of (B, K >= 2, 3) ego-frame plans at their first waypoint (t = dt): the arc length
    from the ego through the first to the second waypoint over 2 dt, the central difference that the
    world's kinematic ego follows (``world.ego.planned_speed_mps``)."""
    first, second = plan_ego[:, 0, :2], plan_ego[:, 1, :2]
    return (_norm(first) + _norm(second - first)) / (2.0 * dt_s)


def _norm(vectors: torch.Tensor) -> torch.Tensor:
    return torch.sqrt((vectors**2).sum(-1) + 1e-12)  # the epsilon keeps the gradient finite at a standstill


def unicycle_controls_for_plan(
    speed_mps: torch.Tensor, plan_ego: torch.Tensor, dt_s: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """(acceleration m/s^2, yaw rate rad/s), each (B,), with which the unicycle follows (B, K, 3) ego-frame
    plans for one step of ``dt_s``: the speed becomes the plan's at its first waypoint, the yaw that of the
    first waypoint. The speed comes from the plan alone, not from inverting the step for the first waypoint's
    distance (v' = 2 d / dt - v): that inversion hands every speed error on to the next step, sign flipped."""
    return (planned_speed_torch(plan_ego, dt_s) - speed_mps) / dt_s, plan_ego[:, 0, 2] / dt_s
