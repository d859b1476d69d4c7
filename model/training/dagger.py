"""DAgger for the raster networks (Ross et al. 2011): rounds of "the learner drives, the expert labels the
states it visits, retrain on all the data so far".

Round 0 trains ``config.network`` on the given data as ``train`` does. Round r >= 1 has ``collect`` drive
with round r - 1's best checkpoint and write the expert's labels as a new l5kit zarr (world.dagger does it
in the mock world; ``model`` does not import the world, so the collector is passed in), appends that zarr
to the data, and trains round r from round r - 1's weights on everything so far, with the same budget per
round (``config.epochs`` / ``max_minutes``). Each round's run lives in ``OUT/round_R``, its data in
``OUT/dagger_R.zarr``.

Resumable: ``OUT/dagger.json`` records every finished collection and training (rewritten atomically after
each). A rerun skips what is recorded, resumes an unfinished training from its own resume state, and
collects again where a collection did not finish (a finished one is renamed into place as its last act).
"""

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from model.files import atomic_write
from model.training.config import TrainConfig

STATE_FILE = "dagger.json"
# Seeds of DAgger's episodes: clear of the shipped recipe's training (1000..), validation (5000..) and the
# held-out evaluation seeds (0..).
DAGGER_SEED = 2000

# (checkpoint of the learner, zarr to write, round) -> figures of the collection (JSON-able)
Collector = Callable[[Path, Path, int], Mapping[str, Any]]


class DaggerRound(BaseModel):
    round: int
    data: Path | None = None  # the zarr this round added (None for round 0)
    collection: dict[str, Any] = {}
    checkpoint: Path | None = None  # best checkpoint of this round's training, once finished
    best_val_loss: float | None = None


class DaggerState(BaseModel):
    network: str
    train_data: list[Path]
    rounds: list[DaggerRound] = []


def run_dagger(
    config: TrainConfig, train_data: list[Path], val_data: Path, rounds: int, collect: Collector
) -> DaggerState:
    """``rounds`` DAgger rounds after round 0 in ``config.out_dir``; returns what dagger.json records."""
    if config.regime is not None:
        raise ValueError(f"DAgger is for the raster networks; {config.network!r} trains with a regime")
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = _load_state(out, config.network, train_data)
    previous: Path | None = config.init_checkpoint
    for number in range(rounds + 1):
        record = _round(state, number)
        if number > 0 and record.data is None:
            assert previous is not None  # round number - 1 finished training
            zarr = out / f"dagger_{number}.zarr"
            if not zarr.exists():  # present: collected, renamed, then interrupted before the record
                record.collection = dict(collect(previous, zarr, number))
            record.data = zarr
            _save_state(out, state)
        if record.checkpoint is None:
            result = _train_round(config, out / f"round_{number}", _data(state, number), val_data, previous)
            record.checkpoint, record.best_val_loss = result
            _save_state(out, state)
        previous = record.checkpoint
    return state


def _train_round(
    config: TrainConfig, run_dir: Path, data: list[Path], val_data: Path, init: Path | None
) -> tuple[Path, float]:
    from model.data.dataset import EgoPlanningDataset
    from model.training.trainer import STATE_NAME, train  # torch: only once a round trains

    round_config = config.model_copy(
        update={"out_dir": run_dir, "resume": (run_dir / STATE_NAME).exists(), "init_checkpoint": init}
    )
    rasters = config.raster_config()
    result = train(round_config, EgoPlanningDataset(data, rasters), EgoPlanningDataset(val_data, rasters))
    return result.best_checkpoint, result.best_val_loss


def _data(state: DaggerState, number: int) -> list[Path]:
    """The training data of round ``number``: the original data and every zarr of rounds 1 .. number."""
    return list(state.train_data) + [r.data for r in state.rounds if r.data is not None and r.round <= number]


def _round(state: DaggerState, number: int) -> DaggerRound:
    for record in state.rounds:
        if record.round == number:
            return record
    state.rounds.append(DaggerRound(round=number))
    return state.rounds[-1]


def _load_state(out: Path, network: str, train_data: list[Path]) -> DaggerState:
    path = out / STATE_FILE
    if not path.exists():
        return DaggerState(network=network, train_data=train_data)
    state = DaggerState.model_validate_json(path.read_text())
    if state.network != network or state.train_data != train_data:
        raise ValueError(
            f"{path} is a DAgger run of {state.network!r} on {[str(p) for p in state.train_data]}; "
            f"choose another --out for {network!r} on {[str(p) for p in train_data]}"
        )
    return state


def _save_state(out: Path, state: DaggerState) -> None:
    atomic_write(out / STATE_FILE, state.model_dump_json(indent=2).encode())
