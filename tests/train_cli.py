"""``bcssn-sim train`` as the tests run it: parsed and run in this process, tiny and on the CPU."""

import argparse
from pathlib import Path

from bcssn_sim.cli.train import configure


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
