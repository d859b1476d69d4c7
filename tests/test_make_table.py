"""`make table` makes every row of Table 1: Urban Driver's four regimes, ML Planner, ResNet-50, RepVGG, ViT,
SafetyNet, BCSSN in two sizes, BCSSN + safety, expert and constant-velocity, each trained with the same
command and budget, evaluated on TABLE_MILES (100) miles and probed for lane keeping; and DAgger's before and
after at the same minutes (read from `make -n`)."""

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _network(checkpoint: str) -> list[str]:
    return ["--planner", "network", "--checkpoint", checkpoint]


ROWS = {
    "BC (vectorized)": _network("out/train/vectorized-bc/best.safetensors"),
    "BC-perturb (vectorized), our ML Planner": _network("out/train/vectorized-bc-perturb/best.safetensors"),
    "MS Prediction (vectorized)": _network("out/train/vectorized-ms-prediction/best.safetensors"),
    "Urban Driver (vectorized)": _network("out/train/vectorized-urban-driver/best.safetensors"),
    "ResNet-50": _network("out/train/resnet50/best.safetensors"),
    "RepVGG-A0": _network("out/train/repvgg_a0/best.safetensors"),
    "ViT-Tiny": _network("out/train/vit_tiny/best.safetensors"),
    "SafetyNet (ML Planner + safety layer)": [
        "--planner",
        "safetynet",
        "--checkpoint",
        "out/train/vectorized-bc-perturb/best.safetensors",
    ],
    "BCSSN (bcssn_t)": _network("out/train/bcssn/best.safetensors"),
    "BCSSN-S (bcssn_s)": _network("out/train/bcssn_s/best.safetensors"),
    "BCSSN + safety layer": ["--planner", "network", "--checkpoint", "out/train/bcssn/best.safetensors", "--safety"],
    "expert": ["--planner", "expert"],
    "constant-velocity": ["--planner", "constant-velocity"],
}


def _flag(command: list[str], flag: str) -> str:
    return command[command.index(flag) + 1]


def _dry_run(target: str) -> list[list[str]]:
    # -B: every rule as if nothing were made yet (out/ may hold files from an earlier run)
    done = subprocess.run(["make", "-n", "-B", target], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return [shlex.split(line) for line in done.stdout.replace("\\\n", " ").splitlines() if "bcssn-sim" in line]


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_table_evaluates_and_probes_every_row_of_table_1():
    commands = _dry_run("results/table1.md")
    evals = {_flag(c, "--label"): c for c in commands if "eval" in c}
    assert set(evals) == set(ROWS)
    for label, planner in ROWS.items():
        command = evals[label]
        assert _flag(command, "--miles") == "100" and "--seed" in command, command
        flags = command[command.index("--planner") : command.index("--json")]
        assert flags == planner, (label, flags)
    probes = [c for c in commands if "lane-keeping" in c]
    assert len(probes) == len(ROWS)
    (report,) = [c for c in commands if "report" in c]
    assert sum(arg.startswith("out/eval/") for arg in report) == len(ROWS)
    paper = dict(report[i + 1].split("=", 1) for i, arg in enumerate(report) if arg == "--paper")
    assert set(paper) <= set(ROWS) and paper["BCSSN (bcssn_t)"] == "3.7"  # the published figures name real rows


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_table_trains_every_network_with_the_same_command_and_budget():
    trainings = [c for c in _dry_run("results/table1.md") if "train" in c]
    models = sorted(_flag(c, "--model") + (f":{_flag(c, '--regime')}" if "--regime" in c else "") for c in trainings)
    assert models == sorted(
        [
            "bcssn",
            "bcssn_s",
            "resnet50",
            "repvgg_a0",
            "vit_tiny",
            *(f"vectorized:{r}" for r in ("bc", "bc-perturb", "ms-prediction", "urban-driver")),
        ]
    )

    shared = {tuple(c[: c.index("--model")]) for c in trainings}  # data, epochs, loss weights, budget
    assert len(shared) == 1, shared
    assert all(_flag(c, "--max-minutes") == "20" for c in trainings)


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_dagger_compares_one_round_against_the_same_minutes_on_the_expert_data():
    commands = _dry_run("results/dagger.md")
    trainings = {_flag(c, "--out"): c for c in commands if "train" in c}
    table, dagger, plain = (
        trainings[f"out/{run}"] for run in ("train/bcssn", "dagger/bcssn-dagger", "dagger/bcssn-no-dagger")
    )
    assert _flag(dagger, "--init-checkpoint") == "out/train/bcssn/best.safetensors"
    assert _flag(plain, "--init-checkpoint") == "out/dagger/bcssn-dagger/round_0/best.safetensors"
    # one command and budget per round: the DAgger run trains round 0 and round 1, the other round 0's weights once more
    assert dagger[: dagger.index("--init-checkpoint")] == plain[: plain.index("--init-checkpoint")]
    assert _flag(dagger, "--dagger-rounds") == "1" and "--dagger-rounds" not in plain
    assert dagger[: dagger.index("--lr")] == table[: table.index("--lr")]  # the table's data
    evals = {_flag(c, "--label"): _flag(c, "--checkpoint") for c in commands if "eval" in c}
    assert evals == {
        "BCSSN (bcssn_t)": "out/train/bcssn/best.safetensors",
        "BCSSN, same minutes without DAgger": "out/dagger/bcssn-no-dagger/best.safetensors",
        "BCSSN + DAgger (1 round)": "out/dagger/bcssn-dagger/round_1/best.safetensors",
    }
    assert {_flag(c, "--miles") for c in commands if "eval" in c} == {"100"}
