"""Everything that defines a training run; stored in every checkpoint's JSON."""

from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

if TYPE_CHECKING:  # model.raster imports cv2, which `train --help` must not
    from model.raster import RasterConfig

# The vectorized network's training regimes (model.training.regimes says what each one is).
Regime = Literal["bc", "bc-perturb", "ms-prediction", "urban-driver"]
REGIMES: tuple[str, ...] = get_args(Regime)
# model.raster's style names (model.raster.RasterStyleName; tests/test_checkpoint_input.py keeps the two equal).
RasterStyle = Literal["bcssn", "l5kit"]
# model.data.vectorize.AGENT_HISTORIES
AgentHistory = Literal["observed", "constant-velocity"]


class TrainConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    network: str = Field(
        "bcssn", description="network name (bcssn = bcssn_t, bcssn_s, resnet50, repvgg_a0, vit_tiny, vectorized)"
    )
    network_overrides: dict[str, Any] = Field(default_factory=dict, description="network config fields to override")
    out_dir: Path = Field(description="run directory (checkpoints, resume state, log)")
    epochs: int = Field(30, ge=1, description="epochs at most")
    batch_size: int = Field(32, ge=1, description="samples per step and process (the global batch: x world size)")
    lr: float = Field(1e-3, gt=0, description="peak learning rate (cosine decay)")
    weight_decay: float = Field(0.05, ge=0, description="AdamW weight decay")
    warmup_epochs: float = Field(0.0, ge=0, description="linear warm-up, epochs")
    min_lr_factor: float = Field(0.01, ge=0, le=1, description="cosine floor, as a fraction of lr")
    patience: int = Field(5, ge=1, description="early stopping: epochs without a better validation loss")
    # l5kit's loss weighs 1, 1, 1. A single-frame raster does not show the ego's speed, so much of the x error
    # cannot be learned away, and at 1, 1, 1 it drowns the lateral signal: networks trained so did not learn to
    # keep their lane (results/table1-reading.md).
    loss_weights: tuple[float, float, float] = Field(
        (1.0, 30.0, 300.0),
        description="weights of the x_m, y_m, yaw_rad squared errors (l5kit: 1 1 1)",
        json_schema_extra={"metavar": ["X", "Y", "YAW"]},
    )
    grad_clip_norm: float | None = Field(5.0, gt=0, description="gradient norm clip (guards the LSTMs)")
    seed: int = Field(0, description="seed of the initialisation, the sampling and the data order")
    max_minutes: float | None = Field(
        None, gt=0, description="wall-clock budget, summed over resumes (the cosine schedule anneals by it)"
    )
    max_samples: int | None = Field(None, ge=1, description="train on a seeded subset of this many samples")
    num_workers: int = Field(0, ge=0, description="DataLoader workers")
    device: str = Field("auto", description="auto (CUDA when present) | cpu | cuda")
    resume: bool = Field(False, description="continue the run in the run directory from its last epoch")
    init_checkpoint: Path | None = Field(
        None, description="start from this checkpoint's weights (same network) instead of a random initialisation"
    )
    progress: bool = Field(True, description="progress bars")
    regime: Regime | None = Field(
        None, description="training regime of the vectorized network (model.training.regimes); raster networks: none"
    )
    unroll_steps: int = Field(8, ge=1, description="closed-loop steps of ms-prediction / urban-driver (0.1 s each)")
    raster_style: RasterStyle = Field(
        "bcssn",
        description="how the raster networks' training rasters are drawn (model.raster): bcssn (the default, what "
        "the shipped checkpoints were trained on) or l5kit (exactly l5kit's py_semantic); the checkpoint records "
        "it and its planners render the same",
    )

    history_frames: int = Field(
        0,
        ge=0,
        le=50,
        description="past frames the raster networks' rasters draw besides the current one (l5kit's "
        "history_num_frames; model.raster); the checkpoint records it and the server gives its planner that history",
    )
    history_step: int = Field(
        1, ge=1, le=10, description="0.1 s frames between two history frames (l5kit's history_step_size)"
    )
    agent_history: AgentHistory = Field(
        "observed",
        description="the vectorized network's agent histories: observed (their logged past states, masked where "
        "not observed; the server gives the world's) or constant-velocity (extrapolated from the present, as "
        "checkpoints before observed histories were trained)",
    )

    def raster_config(self) -> "RasterConfig":
        """The rasters a raster network of this run is trained on (and its checkpoint records)."""
        from model.raster import RasterConfig

        return RasterConfig(
            style=self.raster_style, history_num_frames=self.history_frames, history_step_size=self.history_step
        )

    @model_validator(mode="after")
    def _regime_only_for_vectorized(self) -> "TrainConfig":
        if (self.network == "vectorized") != (self.regime is not None):
            raise ValueError(
                "--regime is required with --model vectorized and only with it "
                f"(network {self.network!r}, regime {self.regime!r})"
            )
        return self
