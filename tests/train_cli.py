"""``bcssn-sim train`` as the tests run it: parsed and run in this process, tiny and on the CPU; and a
mock-world recording to train on."""

import argparse
from pathlib import Path

from bcssn_sim.cli.train import configure
from model.data.writer import ZarrEpisodeWriter
from model.planners.expert import ExpertPlanner
from world.loop import run_local_episode
from world.recording import EpisodeRecorder
from world.sim import MockWorld


def record_expert_episode(path: Path) -> Path:
    """One expert episode of the mock world (lead_brake, seed 3), recorded as an l5kit zarr at ``path`` (with its
    pushes) through the project's recorder; ``path``."""
    with ZarrEpisodeWriter(path) as writer:
        run_local_episode(MockWorld(), ExpertPlanner(), "lead_brake", 3, hooks=EpisodeRecorder(writer))
    return path


def parse_train(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    configure(parser)
    return parser.parse_args(argv)


def run_train(argv: list[str]) -> int:
    args = parse_train(argv)
    return args.run(args)


def tiny_train_argv(model: str, data: Path, out: Path, *settings: str) -> list[str]:
    """A run of ``model`` on 16 samples of ``data`` (validated on ``data`` too) into ``out``, in batches of 8 on the
    CPU without progress bars; ``settings`` are the network's ``--set`` values."""
    argv = ["--model", model, "--data", str(data), "--val", str(data), "--out", str(out)]
    argv += ["--batch-size", "8", "--max-samples", "16", "--no-progress", "--device", "cpu"]
    for setting in settings:
        argv += ["--set", setting]
    return argv
