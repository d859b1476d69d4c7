"""``bcssn-sim train``: train a planner network (``model.training``). torch is imported inside ``run`` so
--help is instant.

Multi-GPU: ``torchrun --nproc_per_node N $(which bcssn-sim) train ...`` (one process per GPU;
--batch-size is per process).
"""

import argparse
import json
import os
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from model.training.config import REGIMES, TrainConfig
from model.training.dagger import DAGGER_SEED

HELP = "train a planner network on l5kit-format zarr data"

_FIELDS = TrainConfig.model_fields


def _default(name: str) -> Any:
    return _FIELDS[name].default


def _override(text: str) -> tuple[str, Any]:
    """KEY=VALUE with VALUE parsed as JSON when it is JSON (numbers, lists), else kept as a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model",
        default=_default("network"),
        help="network name (bcssn = bcssn_t, bcssn_s, resnet50, repvgg_a0, vit_tiny, vectorized)",
    )
    parser.add_argument(
        "--regime",
        choices=REGIMES,
        default=None,
        help="training regime of --model vectorized (Urban Driver's: bc, bc-perturb, ms-prediction, urban-driver)",
    )
    parser.add_argument(
        "--unroll-steps",
        type=int,
        default=_default("unroll_steps"),
        help="closed-loop steps of ms-prediction / urban-driver (0.1 s each)",
    )
    parser.add_argument("--data", type=Path, required=True, help="training l5kit zarr")
    parser.add_argument("--val", type=Path, required=True, help="validation l5kit zarr")
    parser.add_argument("--out", type=Path, required=True, help="run directory (checkpoints, resume state, log)")
    parser.add_argument("--epochs", type=int, default=_default("epochs"))
    parser.add_argument("--batch-size", type=int, default=_default("batch_size"), help="per process")
    parser.add_argument("--lr", type=float, default=_default("lr"), help="peak learning rate (cosine decay)")
    parser.add_argument("--weight-decay", type=float, default=_default("weight_decay"))
    parser.add_argument("--warmup-epochs", type=float, default=_default("warmup_epochs"))
    parser.add_argument("--patience", type=int, default=_default("patience"), help="early-stopping patience, epochs")
    parser.add_argument(
        "--loss-weights",
        type=float,
        nargs=3,
        default=_default("loss_weights"),
        metavar=("X", "Y", "YAW"),
        help="weights of the x_m, y_m, yaw_rad squared errors (l5kit: 1 1 1)",
    )
    parser.add_argument("--seed", type=int, default=_default("seed"))
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last epoch")
    parser.add_argument(
        "--init-checkpoint",
        type=Path,
        default=None,
        help="start from this checkpoint's weights (same network) instead of a random initialisation",
    )
    parser.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget (equal-budget comparisons)")
    parser.add_argument("--max-samples", type=int, default=None, help="train on a seeded subset of N samples")
    parser.add_argument("--num-workers", type=int, default=_default("num_workers"), help="DataLoader workers")
    parser.add_argument("--device", default=_default("device"), help="auto | cpu | cuda")
    parser.add_argument(
        "--set",
        dest="overrides",
        type=_override,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a network config field, e.g. --set stage_depths=[1,1,1,1] (repeatable)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    dagger = parser.add_argument_group("DAgger (raster networks; model.training.dagger)")
    dagger.add_argument(
        "--dagger-rounds",
        type=int,
        default=0,
        metavar="K",
        help="after training, K rounds of: the network drives the mock world, the expert labels the states it "
        "visits (OUT/dagger_R.zarr), training goes on from the last weights on all the data (OUT/round_R); "
        "rerun the same command to resume (OUT/dagger.json)",
    )
    dagger.add_argument("--dagger-episodes", type=int, default=10, help="suite episodes driven per round")
    dagger.add_argument("--dagger-seed", type=int, default=DAGGER_SEED, help="seed of round 1's first episode")
    dagger.add_argument(
        "--dagger-label-every", type=int, default=5, metavar="STEPS", help="label every STEPS-th visited state"
    )
    parser.set_defaults(run=run)


def _datasets(config: TrainConfig, train_path: Path, val_path: Path) -> tuple[Any, Any]:
    """Rasters for the raster networks; polyline windows of the regime's length for the vectorized one."""
    if config.regime is None:
        from model.data.dataset import EgoPlanningDataset

        return EgoPlanningDataset(train_path), EgoPlanningDataset(val_path)
    from model.data.vector_dataset import VectorUnrollDataset
    from model.training.regimes import window_steps

    steps = window_steps(config.regime, config.unroll_steps)
    return VectorUnrollDataset(train_path, steps), VectorUnrollDataset(val_path, steps)


def _train_config(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(
        network=args.model,
        network_overrides=dict(args.overrides),
        out_dir=args.out,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        warmup_epochs=args.warmup_epochs,
        patience=args.patience,
        loss_weights=tuple(args.loss_weights),
        seed=args.seed,
        max_minutes=args.max_minutes,
        max_samples=args.max_samples,
        num_workers=args.num_workers,
        device=args.device,
        resume=args.resume,
        init_checkpoint=args.init_checkpoint,
        progress=not args.no_progress,
        regime=args.regime,
        unroll_steps=args.unroll_steps,
    )


def run(args: argparse.Namespace) -> int:
    from model.data.l5kit_zarr import DatasetError
    from model.training.trainer import train

    try:
        config = _train_config(args)
    except ValidationError as exc:  # e.g. --model vectorized without --regime: one line, no traceback
        print(f"bcssn-sim train: {'; '.join(error['msg'] for error in exc.errors())}")
        return 2
    if args.dagger_rounds > 0:
        return _run_dagger(config, args)
    try:
        datasets = _datasets(config, args.data, args.val)
    except DatasetError as exc:  # a path that is no dataset: the user's to fix, one line
        print(f"bcssn-sim train: {exc}")
        return 2
    result = train(config, *datasets)
    if os.environ.get("RANK", "0") != "0":  # under torchrun, one summary is enough
        return 0
    regime = "" if config.regime is None else f" ({config.regime})"
    print(
        f"{config.network}{regime}: {result.epochs_completed} epochs ({result.stop_reason}), "
        f"best val loss {result.best_val_loss:.5f} -> {result.best_checkpoint}"
    )
    return 0


def _run_dagger(config: TrainConfig, args: argparse.Namespace) -> int:
    from model.training.dagger import run_dagger
    from world.dagger import mock_world_collector

    if config.regime is not None:
        print(f"bcssn-sim train: --dagger-rounds is for the raster networks, not {config.network} ({config.regime})")
        return 2
    collect = mock_world_collector(args.dagger_episodes, args.dagger_seed, args.dagger_label_every)
    state = run_dagger(config, [args.data], args.val, args.dagger_rounds, collect)
    for record in state.rounds:
        collected = record.collection
        added = (
            ""
            if not collected
            else (
                f", +{collected['labelled_frames']} labelled states from {collected['learner_miles']:.2f} learner miles"
                f" ({collected['learner_collisions']} collisions)"
            )
        )
        print(f"round {record.round}: best val loss {record.best_val_loss:.5f} -> {record.checkpoint}{added}")
    return 0
