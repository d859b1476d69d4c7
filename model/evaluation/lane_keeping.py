"""The lane-keeping probe's result: a least-squares fit of the plan's last lateral position (m, ego
frame, left +) as ``offset_gain * d + heading_gain_per_rad * psi + bias_m`` over perturbed starts
(the probe itself drives the mock world: ``world.lane_keeping``)."""

from pathlib import Path

import numpy as np
from pydantic import BaseModel, Field

from model.files import atomic_write


class LaneKeepingResponse(BaseModel):
    planner: str
    checkpoint: str | None = None
    episodes: int = Field(ge=0)
    seed: int
    offset_gain: float = Field(description="m of planned lateral position per m of offset (left +)")
    heading_gain_per_rad: float = Field(description="m of planned lateral position per rad of heading error (CCW +)")
    bias_m: float
    residual_rms_m: float
    samples: int = Field(ge=0)

    def write(self, path: Path) -> None:
        atomic_write(path, self.model_dump_json(indent=2) + "\n")

    @classmethod
    def read(cls, path: Path) -> "LaneKeepingResponse":
        return cls.model_validate_json(path.read_text())


def fit_lane_keeping(
    offsets_m: np.ndarray,
    headings_rad: np.ndarray,
    plan_end_y_m: np.ndarray,
    *,
    planner: str,
    checkpoint: str | None,
    episodes: int,
    seed: int,
) -> LaneKeepingResponse:
    """Least squares of ``plan_end_y_m`` on (offset, heading, 1)."""
    design = np.stack([offsets_m, headings_rad, np.ones_like(offsets_m)], axis=1)
    coefficients, *_ = np.linalg.lstsq(design, plan_end_y_m, rcond=None)
    residual = plan_end_y_m - design @ coefficients
    return LaneKeepingResponse(
        planner=planner,
        checkpoint=checkpoint,
        episodes=episodes,
        seed=seed,
        offset_gain=float(coefficients[0]),
        heading_gain_per_rad=float(coefficients[1]),
        bias_m=float(coefficients[2]),
        residual_rms_m=float(np.sqrt(np.mean(residual**2))),
        samples=int(plan_end_y_m.size),
    )
