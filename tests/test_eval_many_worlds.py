"""Many worlds: per-episode outcomes do not depend on how many worlds or world processes ran them, the
mileage target picks the same episodes, and a world process that dies loses no episode silently."""

import signal
import subprocess

import pytest
from local_server import serve, world_against

from bcssn_sim.cli import main
from bcssn_sim.run.dispatch import Dispatcher, EpisodeTarget
from bcssn_sim.run.processes import child_env, cli_command
from bridge.endpoints import free_endpoint
from model.evaluation.result import EvalResult


def _eval(tmp_path, planner: str, worlds: int, processes: int, miles: float) -> EvalResult:
    out = tmp_path / f"{planner}-{worlds}-{processes}.json"
    assert (
        main(
            [
                "eval",
                "--planner",
                planner,
                "--miles",
                str(miles),
                "--worlds",
                str(worlds),
                "--world-processes",
                str(processes),
                "--no-record",
                "--ego-model",
                "kinematic",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    return EvalResult.read(out)


@pytest.mark.timeout(180)
@pytest.mark.parametrize("planner", ["expert", "constant-velocity"])
@pytest.mark.slow
def test_outcomes_are_the_same_for_one_world_and_eight_in_two_processes(tmp_path, planner):
    one = _eval(tmp_path, planner, 1, 1, miles=0.2)
    many = _eval(tmp_path, planner, 8, 2, miles=0.2)
    assert (one.run.worlds, many.run.worlds, many.run.world_processes) == (1, 8, 2)
    assert [e.episode_id for e in one.episodes] == list(range(len(one.episodes)))
    assert len(one.episodes) >= 2 and one.miles >= 0.2 > one.miles - one.episodes[-1].miles
    assert one.episodes == many.episodes  # scenario, seed, steps, miles (exactly) and collisions by type
    assert one.collisions_per_1000_miles == many.collisions_per_1000_miles
    assert many.batching.mean_batch_size > 1.0  # the server really planned several worlds at once


def _world_processes(endpoint: str, count: int) -> list[subprocess.Popen]:
    command = cli_command(
        "world", "--connect", endpoint, "--episodes-from-stdin", "--no-progress", "--ego-model", "kinematic"
    )
    return [
        subprocess.Popen(
            command + ["--world-id", f"dies-{k}"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=child_env(),
        )
        for k in range(count)
    ]


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_the_episodes_of_a_world_process_that_dies_are_rerun_elsewhere_or_reported_missing():
    endpoint = free_endpoint()
    with serve(endpoint, "constant-velocity"):
        processes = _world_processes(endpoint, 2)
        dispatcher = Dispatcher(processes, [1, 1], EpisodeTarget(episodes=4))
        killed = []

        def kill_one_running(_) -> None:
            if not killed:
                victim = next(w for w in dispatcher.workers if w.in_flight)
                killed.append(sorted(victim.in_flight))
                victim.process.send_signal(signal.SIGKILL)

        dispatcher.on_episode = kill_one_running
        outcome = dispatcher.run()
        assert [e.episode_id for e in outcome.episodes] == [0, 1, 2, 3] and outcome.target_met
        assert outcome.rerun == killed[0] and not outcome.missing
        assert "exited with code -9" in outcome.errors[0]

        (alone,) = _world_processes(endpoint, 1)
        dispatcher = Dispatcher([alone], [1], EpisodeTarget(episodes=3))
        dispatcher.on_episode = lambda _: alone.send_signal(signal.SIGKILL)
        outcome = dispatcher.run()
        assert [e.episode_id for e in outcome.episodes] == [0] and outcome.missing == [1, 2]
        assert not outcome.target_met


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--scenario", "nope"], "unknown scenario 'nope'; known: plain"),
        (["--worlds", "2", "--record-zarr", "x.zarr"], "use --worlds 1"),
    ],
)
def test_bad_run_shapes_are_refused_before_anything_starts(flags, message, capsys):
    assert main(["eval", "--planner", "expert", "--no-record", *flags]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.timeout(300)
def test_a_planner_device_the_server_lacks_stops_the_run_with_the_servers_reason(capfd):
    assert main(["eval", "--planner", "bcssn", "--planner-device", "cuda:99", "--episodes", "1", "--no-record"]) == 2
    err = capfd.readouterr().err
    assert "planner device 'cuda:99'" in err and "the server exited with code 2 before it was ready" in err


@pytest.mark.timeout(120)
def test_one_world_process_with_two_worlds_runs_every_episode_once(tmp_path):
    out = tmp_path / "world.json"
    flags = ["--episodes", "3", "--worlds", "2", "--scenario", "lead_brake", "--seed", "7", "--no-progress"]
    assert world_against("constant-velocity", *flags, "--json", str(out)) == 0
    result = EvalResult.read(out)
    assert result.planner == "constant-velocity" and result.run.worlds == 2
    assert [(e.episode_id, e.scenario, e.seed) for e in result.episodes] == [(i, "lead_brake", 7 + i) for i in range(3)]
    assert result.collisions_per_1000_miles.front.count >= 3  # constant velocity into each braking lead car
