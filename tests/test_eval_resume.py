"""eval --resume: a stopped (or finished) evaluation goes on from its own result file; the episodes it
held are kept, the rest are run, and the result is what one uninterrupted run gives; a result of another
run, or a target that would drop episodes, is refused in one line."""

import hashlib
import json
import shutil
from pathlib import Path

import pytest
import torch

from bcssn_sim.cli import main
from bcssn_sim.run.dispatch import Dispatcher, EpisodeTarget
from model.evaluation.result import EvalResult
from model.networks import create_network
from model.networks.checkpoint import save_checkpoint

RUN = ["eval", "--planner", "expert", "--scenario", "lead_brake", "--no-record", "--ego-model", "kinematic"]


def _eval(*flags: str) -> int:
    return main([*RUN, *flags])


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_a_resumed_run_keeps_the_episodes_it_held_and_runs_only_the_rest(tmp_path: Path) -> None:
    whole, part = tmp_path / "whole.json", tmp_path / "part.json"
    assert _eval("--episodes", "4", "--worlds", "2", "--json", str(whole)) == 0
    assert _eval("--episodes", "2", "--worlds", "1", "--json", str(part)) == 0
    # Stopped after two episodes (as the partial file of a stopped run says), with a mark on episode 1: a resumed
    # run that ran it again would lose the mark.
    stopped = json.loads(part.read_text())
    stopped["complete"] = False
    stopped["episodes"][1]["steps"] += 1000
    part.write_text(json.dumps(stopped))

    assert _eval("--episodes", "4", "--worlds", "2", "--resume", str(part)) == 0
    resumed, uninterrupted = EvalResult.read(part), EvalResult.read(whole)
    assert resumed.complete and resumed.resumed_at == [2]
    assert [e.episode_id for e in resumed.episodes] == [0, 1, 2, 3]
    assert resumed.episodes[1].steps == uninterrupted.episodes[1].steps + 1000  # kept, not run again
    assert resumed.episodes[2:] == uninterrupted.episodes[2:]  # episode i is a function of i alone
    assert resumed.episodes[0] == uninterrupted.episodes[0]
    assert resumed.steps == uninterrupted.steps + 1000 and resumed.miles == pytest.approx(uninterrupted.miles)
    assert resumed.displacement is not None and resumed.displacement.steps_compared < resumed.steps


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_a_resumed_runs_speed_is_of_the_steps_its_wall_time_timed(tmp_path: Path) -> None:
    """Found on the way: a part stopped by a signal writes no wall time, and the resumed result divided all
    its steps by the last part's seconds (ResNet-50's Table 1 run read 242 steps/s where it drove 13)."""
    whole, part = tmp_path / "whole.json", tmp_path / "part.json"
    assert _eval("--episodes", "3", "--worlds", "1", "--json", str(whole)) == 0
    stopped = json.loads(whole.read_text())
    stopped["episodes"] = stopped["episodes"][:2]
    stopped.update(complete=False, wall_s=None, batching=None, displacement=None)  # as a stopped run leaves it
    part.write_text(json.dumps(stopped))

    assert _eval("--episodes", "3", "--worlds", "1", "--resume", str(part)) == 0
    resumed = EvalResult.read(part)
    assert resumed.wall_s is not None and resumed.timed_steps == resumed.episodes[2].steps
    assert resumed.steps_per_s == pytest.approx(resumed.episodes[2].steps / resumed.wall_s)

    # a finished result that is resumed for more episodes times both parts
    assert _eval("--episodes", "4", "--worlds", "1", "--resume", str(part)) == 0
    longer = EvalResult.read(part)
    assert longer.timed_steps == resumed.timed_steps + longer.episodes[3].steps
    assert longer.wall_s is not None and longer.wall_s > resumed.wall_s


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--seed", "3", "--episodes", "3"], "cannot resume: seed 3 (the result has 0)"),
        (["--ego-model", "dynamic", "--episodes", "3"], "ego_model 'dynamic' (the result has 'kinematic')"),
        (["--episodes", "1"], "already holds episodes 0 .. 1, more than --episodes 1; ask for at least 2"),
        (["--miles", "0.01"], "already cover"),
    ],
)
@pytest.mark.timeout(300)
@pytest.mark.slow
def test_a_result_of_another_run_or_a_target_that_drops_episodes_is_refused(
    tmp_path: Path, flags: list[str], message: str, capfd: pytest.CaptureFixture[str]
) -> None:
    result = tmp_path / "result.json"
    assert _eval("--episodes", "2", "--worlds", "1", "--json", str(result)) == 0
    before = result.read_text()
    capfd.readouterr()
    assert _eval(*flags, "--resume", str(result)) == 2
    assert message in capfd.readouterr().err
    assert result.read_text() == before  # nothing was rewritten


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_resuming_with_another_planner_is_refused_by_the_servers_name(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    result = tmp_path / "result.json"
    assert _eval("--episodes", "1", "--worlds", "1", "--json", str(result)) == 0
    capfd.readouterr()
    flags = ["--planner", "expert", "--safety", "--episodes", "2", "--resume", str(result)]
    assert main([*RUN, *flags]) == 2
    assert "cannot resume: planner 'expert+safety'" in capfd.readouterr().err


def test_a_file_that_is_not_an_eval_result_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.json"
    other.write_text('{"hello": 1}')
    assert _eval("--episodes", "2", "--resume", str(other)) == 2
    err = capsys.readouterr().err
    assert f"--resume {other}: not an eval result" in err and len(err.strip().splitlines()) == 1
    assert _eval("--episodes", "2", "--resume", str(other), "--json", str(tmp_path / "elsewhere.json")) == 2
    assert "leave out --json, or give it the same path" in capsys.readouterr().err


def test_the_dispatcher_refuses_finished_episodes_that_are_not_a_prefix() -> None:
    from model.evaluation.episodes import EpisodeMetrics

    gap = [EpisodeMetrics(scenario="plain", seed=0, episode_id=0, steps=1, miles=0.0)]
    gap.append(gap[0].model_copy(update={"episode_id": 2}))
    with pytest.raises(ValueError, match="ids 0 .. K-1"):
        Dispatcher([], [], EpisodeTarget(episodes=3), finished=gap)


@pytest.mark.timeout(400)
@pytest.mark.slow
def test_a_resumed_run_needs_the_same_weights_not_the_same_path(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """Found on the way: a result named its checkpoint by path alone, so a retrained checkpoint at the same
    path (`make` writes every row's to out/train/ROW/) would have gone on from another network's episodes."""
    weights, moved, result = tmp_path / "a.safetensors", tmp_path / "moved" / "a.safetensors", tmp_path / "r.json"
    torch.manual_seed(0)
    save_checkpoint(weights, create_network("vectorized"), "vectorized", {})
    moved.parent.mkdir()
    shutil.copy(weights, moved)
    shutil.copy(weights.with_suffix(".json"), moved.with_suffix(".json"))
    network = ["--planner", "network", "--worlds", "1"]
    assert _eval(*network, "--checkpoint", str(weights), "--episodes", "1", "--json", str(result)) == 0
    assert EvalResult.read(result).checkpoint_sha256 == hashlib.sha256(weights.read_bytes()).hexdigest()

    torch.manual_seed(1)  # retrained, in the same place
    save_checkpoint(weights, create_network("vectorized"), "vectorized", {})
    before = result.read_text()
    capfd.readouterr()
    assert _eval(*network, "--checkpoint", str(weights), "--episodes", "2", "--resume", str(result)) == 2
    assert f"cannot resume: checkpoint '{weights}' is other weights" in capfd.readouterr().err
    assert result.read_text() == before

    assert _eval(*network, "--checkpoint", str(moved), "--episodes", "2", "--resume", str(result)) == 0
    resumed = EvalResult.read(result)
    assert resumed.complete and resumed.resumed_at == [1] and len(resumed.episodes) == 2


@pytest.mark.timeout(400)
@pytest.mark.slow
def test_a_resumed_run_needs_the_same_config_beside_the_weights(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """Found on the way: the weights' digest alone let a run go on after the JSON beside them changed (the
    raster geometry a network reads is in it, not in the weights)."""
    weights, result = tmp_path / "a.safetensors", tmp_path / "r.json"
    torch.manual_seed(0)
    save_checkpoint(weights, create_network("vectorized"), "vectorized", {})
    network = ["--planner", "network", "--worlds", "1", "--checkpoint", str(weights)]
    assert _eval(*network, "--episodes", "1", "--json", str(result)) == 0
    config = weights.with_suffix(".json")
    assert EvalResult.read(result).checkpoint_config_sha256 == hashlib.sha256(config.read_bytes()).hexdigest()

    document = json.loads(config.read_text())
    document["input"]["pixel_size_m"] = 0.25  # the same weights, read at another scale
    config.write_text(json.dumps(document, indent=2))
    before = result.read_text()
    capfd.readouterr()
    assert _eval(*network, "--episodes", "2", "--resume", str(result)) == 2
    assert f"cannot resume: checkpoint '{weights}' has another config beside its weights" in capfd.readouterr().err
    assert result.read_text() == before
