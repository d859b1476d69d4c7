"""The training loop: AdamW, cosine schedule, early stopping, atomic checkpoints, resume, DDP.

Run as one process, or under ``torchrun --nproc_per_node N`` (DistributedDataParallel; each rank
sees a disjoint shard of every epoch, gradients are averaged, only rank 0 writes files).

Files in ``out_dir``:
  best.safetensors + best.json   the network with the lowest validation loss so far
  resume.pt                      model, optimizer, scheduler, counters, RNG after the last epoch
  train_log.jsonl                one line per epoch
"""

import json
import math
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset
from tqdm import tqdm

from model.files import atomic_write
from model.networks import create_model
from model.networks.checkpoint import save_checkpoint, unwrap
from model.networks.registry import raster_input_overrides
from model.training.checkpoint import load_state, save_state
from model.training.config import TrainConfig
from model.training.distributed import Runtime, finish, init_runtime, max_across, shutdown, sum_across
from model.training.loss import availability_weighted_mse, trajectory_targets
from model.training.regimes import BatchLoss, regime_loss
from model.training.schedule import CosineSchedule

BEST_NAME = "best.safetensors"
STATE_NAME = "resume.pt"
LOG_NAME = "train_log.jsonl"


@dataclass
class TrainResult:
    best_checkpoint: Path
    best_val_loss: float
    epochs_completed: int
    stop_reason: str  # "epochs" | "patience" | "time"
    history: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class _Progress:
    """Counters that survive a resume."""

    epoch: int = 0  # epochs completed
    best_val_loss: float = math.inf
    epochs_since_best: int = 0
    elapsed_s: float = 0.0


def train(config: TrainConfig, train_set: Dataset, val_set: Dataset) -> TrainResult:
    """Train ``config.network`` on ``train_set`` (items as EgoPlanningDataset yields, or VectorUnrollDataset
    for the vectorized network's regimes), validating on ``val_set`` after every epoch. Returns on rank 0
    and every other rank alike."""
    runtime = init_runtime(config.device)
    try:
        result = _Run(config, runtime, train_set, val_set).fit()
        finish(runtime)
        return result
    finally:
        shutdown(runtime)


def loss_on_batch(
    model: nn.Module,
    batch: dict[str, torch.Tensor],
    device: torch.device,
    coordinate_weights: tuple[float, float, float],
) -> torch.Tensor:
    """Availability-weighted MSE of ``model`` on one collated dataset batch (weights: TrainConfig.loss_weights)."""
    image = batch["image"].to(device, non_blocking=True)
    target = trajectory_targets(batch["target_positions"], batch["target_yaws"]).to(device, non_blocking=True)
    availability = batch["target_availabilities"].to(device, non_blocking=True)
    return availability_weighted_mse(model(image), target, availability, coordinate_weights)


def batch_loss(config: TrainConfig) -> BatchLoss:
    """``(model, batch, device) -> loss`` of the run: the regime's for the vectorized network, else
    ``loss_on_batch`` with the config's weights."""
    if config.regime is None:
        return partial(loss_on_batch, coordinate_weights=config.loss_weights)
    return regime_loss(config.regime, config.unroll_steps, config.loss_weights)


def seeded_subset(dataset: Dataset, max_samples: int | None, seed: int) -> Dataset:
    """A reproducible random subset of ``max_samples`` items (the whole set when None or larger).

    Indices are sorted so that chunked storage (zarr) is still read mostly in order.
    """
    size = len(dataset)  # type: ignore[arg-type]
    if max_samples is None or max_samples >= size:
        return dataset
    chosen = torch.randperm(size, generator=torch.Generator().manual_seed(seed))[:max_samples]
    return Subset(dataset, sorted(chosen.tolist()))


def _decay_groups(model: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """AdamW groups: decay tensors of rank >= 2 (weights, kernels, ViT's embeddings); biases and
    normalisation scales (rank 1) are not decayed, which would only pull them towards zero."""
    decay = [p for p in model.parameters() if p.ndim >= 2]
    no_decay = [p for p in model.parameters() if p.ndim < 2]
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


class _Run:
    """One training run's objects; ``fit`` is the epoch loop."""

    def __init__(self, config: TrainConfig, runtime: Runtime, train_set: Dataset, val_set: Dataset) -> None:
        self.config = config
        self.runtime = runtime
        self.out_dir = Path(config.out_dir)
        torch.manual_seed(config.seed)
        self.train_set = seeded_subset(train_set, config.max_samples, config.seed)
        # From init_checkpoint's weights when given (DAgger's rounds); a resume below replaces them by its own.
        self.raster_config = config.raster_config()
        # the input layer is the rasters' (history: more channels); explicit overrides win
        overrides = {**raster_input_overrides(config.network, self.raster_config), **config.network_overrides}
        self.net = create_model(config.network, config.init_checkpoint, **overrides).to(runtime.device)
        for role, dataset in (("training", train_set), ("validation", val_set)):
            drawn = getattr(dataset, "raster_config", None)  # EgoPlanningDataset's; synthetic sets have none
            history = getattr(dataset, "agent_history", config.agent_history)  # VectorUnrollDataset's
            if history != config.agent_history:
                raise ValueError(
                    f"the {role} set's agent histories are {history}, the run's {config.agent_history}: the "
                    "checkpoint would describe polylines it was not trained on"
                )
            if drawn is not None and drawn != self.raster_config:
                raise ValueError(
                    f"the {role} set's rasters are drawn as {drawn}, the run's raster style is "
                    f"{config.raster_style!r}, its history {config.history_frames} frames every "
                    f"{config.history_step}: the checkpoint would describe rasters it was not trained on"
                )
        self.batch_loss = batch_loss(config)
        device_ids = [runtime.device.index] if runtime.device.type == "cuda" else None
        self.model: nn.Module = (
            DistributedDataParallel(self.net, device_ids=device_ids) if runtime.distributed else self.net
        )
        self.sampler: DistributedSampler[int] = DistributedSampler(
            self.train_set, num_replicas=runtime.world_size, rank=runtime.rank, shuffle=True, seed=config.seed
        )
        # drop_last: every step has a full batch on every rank (BatchNorm, equal DDP contributions).
        self.train_loader = self._loader(self.train_set, sampler=self.sampler, drop_last=True)
        # Validation shards are disjoint and unpadded, so the summed loss is exact over the val set.
        val_shard = Subset(val_set, range(runtime.rank, len(val_set), runtime.world_size))  # type: ignore[arg-type]
        self.val_loader = self._loader(val_shard, sampler=None, drop_last=False)
        self.steps_per_epoch = len(self.train_loader)
        if self.steps_per_epoch == 0:
            raise ValueError(
                f"{len(self.train_set)} training samples are fewer than one batch of "  # type: ignore[arg-type]
                f"{config.batch_size} x {runtime.world_size} processes"
            )
        self.optimizer = torch.optim.AdamW(_decay_groups(self.net, config.weight_decay), lr=config.lr)
        self.scheduler = CosineSchedule(
            self.optimizer,
            base_lr=config.lr,
            total_steps=config.epochs * self.steps_per_epoch,
            warmup_steps=round(config.warmup_epochs * self.steps_per_epoch),
            min_factor=config.min_lr_factor,
        )
        self.progress = self._start_or_resume()

    def _loader(self, dataset: Dataset, sampler: DistributedSampler | None, drop_last: bool) -> DataLoader:
        workers = self.config.num_workers
        return DataLoader(
            dataset,
            batch_size=self.config.batch_size,
            sampler=sampler,
            shuffle=False,
            drop_last=drop_last,
            num_workers=workers,
            persistent_workers=workers > 0,
            pin_memory=self.runtime.device.type == "cuda",
        )

    def _start_or_resume(self) -> _Progress:
        state_path = self.out_dir / STATE_NAME
        if not self.config.resume:
            if state_path.exists():
                raise FileExistsError(f"{self.out_dir} already holds a run: pass --resume or choose another --out")
            return _Progress()
        if not state_path.exists():
            raise FileNotFoundError(f"--resume: no {STATE_NAME} in {self.out_dir}")
        state = load_state(state_path)
        self.net.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["torch_rng"])
        if self.runtime.device.type == "cuda" and state["cuda_rng"]:
            torch.cuda.set_rng_state_all(state["cuda_rng"])
        if self.runtime.is_main:
            self._truncate_log(state["progress"]["epoch"])
        return _Progress(**state["progress"])

    def _truncate_log(self, epochs_kept: int) -> None:
        """Drop log lines of epochs after the resume state (a crash can leave one behind)."""
        log = self.out_dir / LOG_NAME
        if log.exists():
            lines = [line for line in log.read_text().splitlines() if json.loads(line)["epoch"] <= epochs_kept]
            atomic_write(log, "".join(line + "\n" for line in lines).encode())

    def fit(self) -> TrainResult:
        config, progress = self.config, self.progress
        started = time.monotonic() - progress.elapsed_s
        budget_s = None if config.max_minutes is None else 60.0 * config.max_minutes
        history: list[dict[str, Any]] = []
        out_of_time = False
        # The patience test is part of the loop condition so that resuming a stopped run stays stopped.
        while progress.epoch < config.epochs and progress.epochs_since_best < config.patience and not out_of_time:
            epoch_start = time.monotonic()
            train_loss, out_of_time = self._train_epoch(progress.epoch, started, budget_s)
            val_loss = self.evaluate()
            progress.epoch += 1
            progress.elapsed_s = time.monotonic() - started
            improved = val_loss < progress.best_val_loss
            if improved:
                progress.best_val_loss, progress.epochs_since_best = val_loss, 0
            else:
                progress.epochs_since_best += 1
            record = {
                "epoch": progress.epoch,
                "train_loss": train_loss,
                "val_loss": val_loss,
                "best_val_loss": progress.best_val_loss,
                "lr": self.scheduler.lr,
                "epoch_time_s": time.monotonic() - epoch_start,
                "elapsed_s": progress.elapsed_s,
            }
            history.append(record)
            if self.runtime.is_main:
                self._write_epoch(record, improved)
        if out_of_time:
            stop_reason = "time"
        elif progress.epochs_since_best >= config.patience:
            stop_reason = "patience"
        else:
            stop_reason = "epochs"
        return TrainResult(
            best_checkpoint=self.out_dir / BEST_NAME,
            best_val_loss=progress.best_val_loss,
            epochs_completed=progress.epoch,
            stop_reason=stop_reason,
            history=history,
        )

    def _train_epoch(self, epoch: int, started: float, budget_s: float | None) -> tuple[float, bool]:
        """One pass over this rank's shard. Returns (mean train loss over all ranks, out of time).

        With a budget, the fraction used is agreed on by all ranks each step (the slowest clock
        wins), so every rank uses the same lr and all stop after the same step."""
        self.model.train()
        self.sampler.set_epoch(epoch)
        total, steps, out_of_time = 0.0, 0, False
        bar = tqdm(
            self.train_loader,
            desc=f"epoch {epoch + 1}/{self.config.epochs}",
            disable=not (self.runtime.is_main and self.config.progress),
            leave=False,
        )
        for batch in bar:
            loss = self.batch_loss(self.model, batch, self.runtime.device)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if self.config.grad_clip_norm is not None:
                nn.utils.clip_grad_norm_(self.net.parameters(), self.config.grad_clip_norm)
            self.optimizer.step()
            time_fraction = 0.0
            if budget_s is not None:
                time_fraction = max_across(self.runtime, (time.monotonic() - started) / budget_s)
            self.scheduler.step(time_fraction)
            total, steps = total + loss.item(), steps + 1
            bar.set_postfix(loss=f"{total / steps:.4f}")
            if time_fraction >= 1.0:
                out_of_time = True
                break
        loss_sum, step_count = sum_across(self.runtime, [total, float(steps)])
        return loss_sum / step_count, out_of_time

    @torch.no_grad()
    def evaluate(self) -> float:
        """Validation loss, sample-weighted over the whole validation set (all ranks)."""
        self.model.eval()
        total, count = 0.0, 0
        for batch in self.val_loader:
            size = len(next(iter(batch.values())))
            total += self.batch_loss(self.net, batch, self.runtime.device).item() * size
            count += size
        loss_sum, sample_count = sum_across(self.runtime, [total, float(count)])
        if sample_count == 0:
            raise ValueError("empty validation set")
        return loss_sum / sample_count

    def _write_epoch(self, record: dict[str, Any], improved: bool) -> None:
        """Rank 0: best checkpoint (if improved), then resume state, then the log line."""
        if improved:
            save_checkpoint(
                self.out_dir / BEST_NAME,
                self.net,
                self.config.network,
                self._metadata(record),
                self.raster_config,
                None if self.config.regime is None else {"agent_history": self.config.agent_history},
            )
        save_state(self.out_dir / STATE_NAME, self._state())
        with open(self.out_dir / LOG_NAME, "a") as log:
            log.write(json.dumps(record) + "\n")

    def _metadata(self, record: dict[str, Any]) -> dict[str, Any]:
        return {
            "training": self.config.model_dump(mode="json", exclude={"resume", "progress"}),
            "metrics": record,
            "train_samples": len(self.train_set),  # type: ignore[arg-type]
            "world_size": self.runtime.world_size,
        }

    def _state(self) -> dict[str, Any]:
        return {
            "model": unwrap(self.model).state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "progress": vars(self.progress).copy(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state_all() if self.runtime.device.type == "cuda" else [],
        }
