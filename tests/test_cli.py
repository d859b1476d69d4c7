"""The ``bcssn-sim`` command line: every command's ``--help`` works from the installed console script, a
command module that does not import is an error (not a command marked unavailable), ``--help`` loads no
heavy library, and ``--connect`` is parsed the same way by every command that takes it."""

import subprocess
import sys
from pathlib import Path

import pytest

from bcssn_sim import settings
from bcssn_sim.cli import COMMANDS, build_parser

BCSSN_SIM = Path(sys.executable).parent / "bcssn-sim"
CLI_PACKAGE = Path(__file__).resolve().parents[1] / "bcssn_sim" / "cli"
NOT_COMMANDS = {"__init__", "__main__", "arguments"}  # the package's modules that hold no command


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BCSSN_SIM), *args], capture_output=True, text=True, timeout=120)


def test_every_module_of_the_cli_package_is_a_command_and_follows_the_rule():
    modules = {path.stem for path in CLI_PACKAGE.glob("*.py")} - NOT_COMMANDS
    assert modules == {name.replace("-", "_") for name in COMMANDS}
    for name, module in COMMANDS.items():
        assert module.__name__ == f"bcssn_sim.cli.{name.replace('-', '_')}"
        assert isinstance(module.HELP, str) and module.HELP, name
        assert callable(module.configure), name


def test_the_top_level_help_lists_every_command():
    done = run_cli("--help")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: bcssn-sim ")
    for name, module in COMMANDS.items():
        assert name in done.stdout
        assert module.HELP[:40] in " ".join(done.stdout.split())
    assert "unavailable" not in done.stdout


@pytest.mark.parametrize("command", list(COMMANDS))
def test_help_of_every_command(command):
    done = run_cli(command, "--help")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: bcssn-sim {command} "), done.stdout[:200]
    assert done.stderr == ""


def test_a_command_module_that_does_not_import_fails_loudly():
    # `train` needs model.training.config at import (its defaults); a None entry in sys.modules makes that
    # import fail, as a missing or broken dependency would. The old build_parser showed "[unavailable: ...]"
    # and exited 0.
    code = (
        "import sys; sys.modules['model.training.config'] = None; "
        "from bcssn_sim.cli import main; sys.exit(main(['--help']))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "unavailable" not in done.stdout + done.stderr
    assert "ModuleNotFoundError" in done.stderr and "model.training.config" in done.stderr


def test_help_imports_no_heavy_library():
    code = (
        "import sys; from bcssn_sim.cli import build_parser; build_parser(); "
        "print(' '.join(m for m in ('torch', 'rerun', 'onnxruntime', 'zenoh', 'cv2') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == []


@pytest.mark.parametrize(("command", "dest"), [("serve", settings.SERVER.dest("connect")), ("world", "connect")])
def test_connect_is_the_same_repeatable_endpoint_list_everywhere(command, dest):
    parser = build_parser()
    assert getattr(parser.parse_args([command]), dest, None) is None
    args = parser.parse_args([command, "--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2"])
    assert getattr(args, dest) == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]


def test_python_dash_m_runs_the_same_cli():
    done = subprocess.run(
        [sys.executable, "-m", "bcssn_sim.cli", "protocol", "--help"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: bcssn-sim protocol ")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["serve", "--listen", "nonsense", "--planner", "constant-velocity", "--no-record"],
            "'nonsense' is not a Zenoh endpoint",
        ),
        (["world", "--connect", "tcp:127.0.0.1", "--episodes", "1"], "'tcp:127.0.0.1' is not a Zenoh endpoint"),
        (
            ["eval", "--listen", "bogus/127.0.0.1:1", "--planner", "expert"],
            "'bogus/127.0.0.1:1' is not a Zenoh endpoint",
        ),
        (["lane-keeping", "--planner", "expert", "--episodes", "0"], "--episodes: 0 is not a positive integer"),
        (["lane-keeping", "--planner", "expert", "--seed", "-1"], "--seed: -1 is not a non-negative integer"),
        (["eval", "--planner", "expert", "--seed", "-5"], "--seed: '-5': Input should be greater than or equal to 0"),
        (["world", "--seed", "-1"], "--seed: -1 is not a non-negative integer"),
        (["world", "--worlds", "0"], "--worlds: 0 is not a positive integer"),
        (["demo", "--episodes", "3", "--miles", "1"], "argument --miles: not allowed with argument --episodes"),
        (["eval", "--miles", "0"], "--miles: '0': Input should be greater than 0"),
        (["eval", "--miles", "-3"], "--miles: '-3': Input should be greater than 0"),
        (["eval", "--miles", "inf"], "--miles: 'inf': Input should be a finite number"),
        (["eval", "--miles", "1e400"], "--miles: '1e400': Input should be a finite number"),
        (["eval", "--miles", "nan"], "--miles: 'nan': Input should be a finite number"),
        (["eval", "--miles", "ten"], "--miles: 'ten': Input should be a valid number"),
        (["eval", "--episodes", "0"], "--episodes: '0': Input should be greater than or equal to 1"),
        (["eval", "--worlds", "0"], "--worlds: '0': Input should be greater than or equal to 1"),
        (["demo", "--worlds", "257"], "--worlds: '257': Input should be less than or equal to 256"),
        (["eval", "--world-processes", "0"], "--world-processes: '0': Input should be greater than or equal to 1"),
        (["eval", "--planner-threads", "0"], "--planner-threads: '0': Input should be greater than or equal to 1"),
        (
            ["eval", "--planner-micro-batch", "0"],
            "--planner-micro-batch: '0': Input should be greater than or equal to 1",
        ),
        (["eval", "--planner-device", "tpu"], "--planner-device: 'tpu' is not a planner device"),
        (["report", "a.json", "--out", "t", "--paper", "nonsense"], "--paper: 'nonsense' is not ROW=FIGURES"),
        (
            ["serve", "--zenoh-config", "/nonexistent.json5"],
            "--zenoh-config: '/nonexistent.json5': Path does not point to a file",
        ),
    ],
)
def test_careless_arguments_get_one_line_and_exit_2_before_anything_starts(argv, message, capsys):
    """Found from outside: a malformed endpoint was a zenoh.ZError traceback, --episodes 0 a nan fit."""
    with pytest.raises(SystemExit) as exited:
        build_parser().parse_args(argv)
    assert exited.value.code == 2
    assert message in capsys.readouterr().err


def test_serve_with_a_variable_out_of_range_says_which_in_one_line(capsys, monkeypatch):
    from bcssn_sim.cli import main

    monkeypatch.setenv("BCSSN_PLANNER_BUDGET_MS", "-1")
    assert main(["serve", "--no-record"]) == 2
    err = capsys.readouterr().err
    assert (
        "bcssn-sim serve: --planner-budget-ms (BCSSN_PLANNER_BUDGET_MS): Input should be greater than or equal to 0"
        in err
    )
    assert "Traceback" not in err


def test_train_on_a_path_that_is_no_dataset_says_so_in_one_line(tmp_path, capsys):
    from bcssn_sim.cli import main

    argv = ["train", "--model", "bcssn", "--data", str(tmp_path / "none.zarr"), "--val", str(tmp_path / "none.zarr")]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    assert "not an l5kit zarr or dataset directory" in capsys.readouterr().out


def test_replay_and_report_of_a_binary_file_say_what_it_is_not(tmp_path, capsys):
    from bcssn_sim.cli import main

    junk = tmp_path / "junk.rrd"
    junk.write_bytes(bytes(range(256)) * 20)
    assert main(["replay", str(junk), "--summary"]) == 2
    assert "is not a readable Rerun recording" in capsys.readouterr().err
    assert main(["report", str(junk), "--out", str(tmp_path / "table")]) == 2
    assert "is not a bcssn-sim eval result (bcssn-sim eval --json): not UTF-8 text" in capsys.readouterr().err
