"""ML Planner of Vitelli et al. 2022 (SafetyNet, ICRA) on our data, and SafetyNet = ML Planner + the safety layer.

What the paper's ML planner is: a graph network over a vectorized scene, a PointNet-style local subgraph per
polyline and a global graph of Transformer attention over them, trained by imitation learning on expert
driving (the authors' project page, self-driving-cars.org/papers/2022-safetynet; arXiv 2109.13602). What
stands for it here:

- network: ``vectorized`` (model.networks.vectorized, Urban Driver's network): polylines of lanes, crosswalks
  and agents, PointNet-style per-polyline encoders, global attention — the same family, by the same group;
  no raster network would be the paper's model.
- training: the ``bc-perturb`` regime (model.training.regimes): open-loop imitation of the expert with the
  ego's start pose perturbed and the target rejoining the log (ChauffeurNet's perturbation, which the paper
  cites), not Urban Driver's closed-loop unroll, which came after it. Trained like every other row: the
  same recordings and budget (`bcssn-sim train --model vectorized --regime bc-perturb ...`).

``ml-planner`` refuses a checkpoint of another network or regime, so that the row's label says what it is.
"""

from pathlib import Path

from model.files import checkpoint_config_path
from model.planners.base import Planner
from model.planners.runtime import DEFAULT_RUNTIME, PlannerRuntime
from model.planners.safety import SafetyLayer

ML_PLANNER_NETWORK = "vectorized"
ML_PLANNER_REGIME = "bc-perturb"
ML_PLANNER_NAME = "ml-planner"
SAFETYNET_NAME = "safetynet"
TRAIN_COMMAND = (
    f"bcssn-sim train --model {ML_PLANNER_NETWORK} --regime {ML_PLANNER_REGIME} --data TRAIN.zarr --val VAL.zarr "
    "--out DIR"
)


class MLPlannerCheckpointError(ValueError):
    """A checkpoint that is not the ML Planner's network trained in its regime."""


def ml_planner(checkpoint: Path | None, runtime: PlannerRuntime = DEFAULT_RUNTIME) -> Planner:
    """The ML Planner from ``checkpoint`` (a ``vectorized`` network trained with ``bc-perturb``), in torch on
    ``runtime.device`` with ``runtime.threads``."""
    from model.networks.checkpoint import read_checkpoint_info
    from model.planners.learned import NetworkPlanner

    if checkpoint is None:
        raise MLPlannerCheckpointError(
            f"planner {ML_PLANNER_NAME!r} needs --checkpoint: no ML Planner is shipped; train one: `{TRAIN_COMMAND}`"
        )
    if not checkpoint_config_path(checkpoint).is_file():
        raise FileNotFoundError(f"no checkpoint config {checkpoint_config_path(checkpoint)} beside {checkpoint}")
    info = read_checkpoint_info(checkpoint)
    regime = info.metadata.get("training", {}).get("regime")
    if info.network != ML_PLANNER_NETWORK or regime != ML_PLANNER_REGIME:
        raise MLPlannerCheckpointError(
            f"{checkpoint}: a {info.network!r} network trained with regime {regime!r}; the ML Planner is "
            f"{ML_PLANNER_NETWORK!r} trained with {ML_PLANNER_REGIME!r} (`{TRAIN_COMMAND}`)"
        )
    planner = NetworkPlanner(checkpoint, backend="torch", runtime=runtime)
    planner.name = ML_PLANNER_NAME
    return planner


def safetynet(checkpoint: Path | None, runtime: PlannerRuntime = DEFAULT_RUNTIME) -> Planner:
    """SafetyNet: the ML Planner's plans through the safety layer (its fallback: the expert's in-lane braking)."""
    return SafetyLayer(ml_planner(checkpoint, runtime), name=SAFETYNET_NAME)
