"""What one closed-loop episode produced, as the world measured it."""

from collections.abc import Mapping, Sequence

import numpy as np
from pydantic import BaseModel, Field

from model.evaluation.driving import DrivingTerms
from unity_protocol.messages import CollisionType

METRES_PER_MILE = 1609.344


def no_collisions() -> dict[CollisionType, int]:
    return {t: 0 for t in CollisionType}


class EpisodeOutcome(BaseModel):
    """Episode ``episode_id`` of a run: its scenario and seed (a function of the id alone), its length and
    miles, and the agents it hit by type (each agent counted once, by l5kit's rule)."""

    scenario: str
    seed: int
    episode_id: int = Field(ge=0)
    steps: int = Field(ge=0)
    miles: float = Field(ge=0)
    collisions: dict[CollisionType, int] = Field(default_factory=no_collisions)
    interventions: int = Field(0, ge=0, description="steps whose plan the server's safety layer replaced")
    braked_steps: int = Field(
        0,
        ge=0,
        description="steps the world braked through because the server's planner failed or overran its budget "
        "(world.fallback): driving that was not the planner's",
    )
    driving: DrivingTerms | None = Field(
        None,
        description="route, lanes, rules, comfort, time to collision, fault and the composite scores "
        "(model.evaluation.driving); None in results from before them",
    )


class EpisodeMetrics(EpisodeOutcome):
    """The outcome and the world's round trip of each step (ms), which only the latency summary reads."""

    step_latency_ms: list[float] = Field(default_factory=list)

    def outcome(self) -> EpisodeOutcome:
        return EpisodeOutcome(**self.model_dump(exclude={"step_latency_ms"}))

    @classmethod
    def of_drive(
        cls,
        scenario: str,
        seed: int,
        episode_id: int,
        steps: int,
        ego_path_xy_m: Sequence[np.ndarray],
        collided: Mapping[int, CollisionType],
    ) -> "EpisodeMetrics":
        """A world's record of an episode: the ego's world-frame path so far and the collision type of each
        agent it hit (track id -> type, each agent once)."""
        return cls(
            scenario=scenario,
            seed=seed,
            episode_id=episode_id,
            steps=steps,
            miles=miles_driven(np.array(ego_path_xy_m)),
            collisions={t: sum(1 for c in collided.values() if c == t) for t in CollisionType},
        )


def miles_driven(path_xy_m: np.ndarray) -> float:
    """Length of a (K, 2) world-frame path in miles (sum of segment lengths)."""
    path = np.asarray(path_xy_m, dtype=np.float64).reshape(-1, 2)
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) / METRES_PER_MILE)
