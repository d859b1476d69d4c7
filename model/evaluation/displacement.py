"""Displacement errors of plans against a reference planner's plans on the same observations."""

import numpy as np
from pydantic import BaseModel, Field


def displacement_errors(trajectories: np.ndarray, reference: np.ndarray) -> list[tuple[float, float]]:
    """Per row of (B, 12, 3) plans: (ADE, FDE) in metres of the xy positions against the reference plans."""
    distances = np.linalg.norm(trajectories[:, :, :2] - reference[:, :, :2], axis=-1)
    return [(float(d.mean()), float(d[-1])) for d in distances]


class DisplacementSummary(BaseModel):
    """Mean ADE / FDE (m) over every planned step, against ``reference_planner``."""

    reference_planner: str
    ade_m: float | None
    fde_m: float | None
    steps_compared: int = Field(ge=0)

    @classmethod
    def of(cls, reference_planner: str, errors_m: list[tuple[float, float]]) -> "DisplacementSummary":
        if not errors_m:
            return cls(reference_planner=reference_planner, ade_m=None, fde_m=None, steps_compared=0)
        ade, fde = np.mean(np.asarray(errors_m), axis=0)
        return cls(
            reference_planner=reference_planner, ade_m=float(ade), fde_m=float(fde), steps_compared=len(errors_m)
        )

    def and_then(self, later: "DisplacementSummary | None") -> "DisplacementSummary":
        """The mean errors of this run's part and a ``later`` part of it, weighted by their steps."""
        if later is None or later.steps_compared == 0:
            return self
        if self.steps_compared == 0 or self.ade_m is None or self.fde_m is None:
            return later
        if later.ade_m is None or later.fde_m is None:
            return self
        n, m = self.steps_compared, later.steps_compared
        return DisplacementSummary(
            reference_planner=self.reference_planner,
            ade_m=(n * self.ade_m + m * later.ade_m) / (n + m),
            fde_m=(n * self.fde_m + m * later.fde_m) / (n + m),
            steps_compared=n + m,
        )
