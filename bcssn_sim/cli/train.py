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

from bcssn_sim import settings
from model.training.config import TrainConfig
from model.training.dagger import DAGGER_SEED

HELP = "train a planner network on l5kit-format zarr data"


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
    settings.add_arguments(parser, settings.TRAINING)
    parser.add_argument("--data", type=Path, required=True, help="training l5kit zarr")
    parser.add_argument("--val", type=Path, required=True, help="validation l5kit zarr")
    parser.add_argument(
        "--set",
        dest="overrides",
        type=_override,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a network config field, e.g. --set stage_depths=[1,1,1,1] (repeatable)",
    )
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

        rasters = config.raster_config()
        return EgoPlanningDataset(train_path, rasters), EgoPlanningDataset(val_path, rasters)
    from model.data.vector_dataset import VectorUnrollDataset
    from model.training.regimes import window_steps

    steps = window_steps(config.regime, config.unroll_steps)
    history = config.agent_history
    return VectorUnrollDataset(train_path, steps, agent_history=history), VectorUnrollDataset(
        val_path, steps, agent_history=history
    )


def _train_config(args: argparse.Namespace) -> TrainConfig:
    """The run's config: its flags over the ``BCSSN_TRAIN_*`` variables over the defaults."""
    base = {"network_overrides": dict(args.overrides)}
    return settings.from_arguments(settings.TRAINING, args, base, settings.process_environment())


def run(args: argparse.Namespace) -> int:
    from model.data.l5kit_zarr import DatasetError
    from model.training.trainer import train

    try:
        config = _train_config(args)
    except settings.SettingsError as exc:  # e.g. --model vectorized without --regime: one line, no traceback
        print(f"bcssn-sim train: {exc}")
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
    if config.history_frames:  # the in-process collection loop (world.loop) keeps no history of the episode
        print("bcssn-sim train: --dagger-rounds does not collect with --history-frames yet (no history in its loop)")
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
