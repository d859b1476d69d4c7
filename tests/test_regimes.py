"""Urban Driver's regimes: the torch kinematic model against the numpy one, the unroll's gradients, and
each regime lowering its own loss on a small mock-world recording."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, Dataset, Subset
from train_cli import record_expert_episode, run_train, tiny_train_argv

from dynamics import VehicleState, unicycle_step
from dynamics.kinematic_torch import UnicycleTensors, unicycle_step_torch
from model.data.samples import FUTURE_NUM_FRAMES
from model.data.vector_dataset import VectorUnrollDataset
from model.networks import create_network
from model.networks.checkpoint import save_checkpoint
from model.planners.learned import NetworkPlanner
from model.training.config import REGIMES, TrainConfig
from model.training.regimes import BatchLoss, regime_loss, unroll, window_steps
from world.ego import planned_speed_mps
from world.lane_keeping import lane_keeping_response

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = dict(dim=32, local_layers=2, heads=2)
WEIGHTS = (1.0, 1.0, 1.0)
STEPS = 4


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_expert_episode(tmp_path_factory.mktemp("rec") / "mock.zarr")


def first_batch(recording: Path, steps: int, size: int = 8) -> dict[str, torch.Tensor]:
    dataset = VectorUnrollDataset(recording, steps)
    return next(iter(DataLoader(Subset(dataset, range(0, len(dataset), len(dataset) // size)), batch_size=size)))


def train_batches(model: torch.nn.Module, loss_fn: BatchLoss, data: Dataset | list, batches: int, lr: float) -> None:
    """``batches`` Adam steps of ``loss_fn``, on shuffled batches of 16 of ``data``, epoch after epoch."""
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    done = 0
    while done < batches:
        for batch in DataLoader(data, batch_size=16, shuffle=True, drop_last=True):
            loss = loss_fn(model, batch, torch.device("cpu"))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            done += 1
            if done == batches:
                return


def test_torch_unicycle_matches_the_numpy_model_step_for_step() -> None:
    rng = np.random.default_rng(0)
    # Hard braking first, so that the clamp at standstill is exercised too.
    controls = np.stack([np.r_[np.full(10, -8.0), rng.uniform(-3, 4, 20)], rng.uniform(-0.5, 0.5, 30)], axis=1)
    state = VehicleState(x_m=3.0, y_m=-1.0, yaw_rad=0.4, speed_mps=6.0)
    tensors = UnicycleTensors(*(torch.tensor([v], dtype=torch.float64) for v in (3.0, -1.0, 0.4, 6.0)))
    stopped = False
    for acceleration, yaw_rate in controls:
        state = unicycle_step(state, acceleration, yaw_rate, 0.1)
        stopped |= state.speed_mps == 0.0
        tensors = unicycle_step_torch(tensors, torch.tensor([acceleration]), torch.tensor([yaw_rate]), 0.1)
        got = [t.item() for t in (tensors.x_m, tensors.y_m, tensors.yaw_rad, tensors.speed_mps)]
        assert got == pytest.approx([state.x_m, state.y_m, state.yaw_rad, state.speed_mps], abs=1e-12)
    assert stopped and state.speed_mps > 0


def test_the_differentiable_unroll_moves_the_ego_as_the_numpy_model(recording: Path) -> None:
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL).double()
    batch = {k: v.double() for k, v in first_batch(recording, STEPS).items()}
    rolled = unroll(model, batch, STEPS, differentiable=True, coordinate_weights=WEIGHTS)
    start = rolled.states[0]
    for row in range(len(batch["log_xy"])):
        state = VehicleState(
            x_m=start.x_m[row].item(),
            y_m=start.y_m[row].item(),
            yaw_rad=start.yaw_rad[row].item(),
            speed_mps=start.speed_mps[row].item(),
        )
        for t in range(STEPS):
            acceleration, yaw_rate = rolled.controls[row, t].tolist()
            state = unicycle_step(state, acceleration, yaw_rate, 0.1)
            simulated = rolled.states[t + 1]
            assert [
                simulated.x_m[row].item(),
                simulated.y_m[row].item(),
                simulated.yaw_rad[row].item(),
                simulated.speed_mps[row].item(),
            ] == pytest.approx([state.x_m, state.y_m, state.yaw_rad, state.speed_mps], abs=1e-9)
    # The ego follows its plan: the speed it reaches is the plan's at its first waypoint, as in the world.
    plans = rolled.plans[0].detach().numpy()
    expected = torch.tensor([planned_speed_mps(plan, 0.1) for plan in plans], dtype=torch.float64)
    torch.testing.assert_close(rolled.states[1].speed_mps, expected)


class ConstantSpeedPlan(torch.nn.Module):
    """A policy that always plans straight ahead at ``speed_mps`` (12 waypoints 0.1 s apart), whatever it sees."""

    def __init__(self, speed_mps: float) -> None:
        super().__init__()
        steps = torch.arange(1, 13, dtype=torch.float64) * 0.1 * speed_mps
        self.register_buffer("trajectory", torch.stack([steps, torch.zeros(12), torch.zeros(12)], dim=-1).double())

    def forward(self, features: torch.Tensor, *_: torch.Tensor) -> torch.Tensor:
        return self.trajectory.expand(len(features), -1, -1)


def test_the_unroll_takes_the_plans_speed_and_does_not_amplify_an_error(recording: Path) -> None:
    """The unrolled ego follows the plan's speed as the world's kinematic ego does (``planned_speed_mps``):
    a logged speed that differs from the plan's is corrected in one step and stays corrected. Inverting the
    midpoint rule for the first waypoint instead (v' = 2 d / dt - v) hands every speed error on with its sign
    flipped, step after step, and the ego's speed input oscillates."""
    batch = {k: v.double() for k, v in first_batch(recording, 6).items()}
    plan_speed = 20.0
    rolled = unroll(ConstantSpeedPlan(plan_speed), batch, 6, differentiable=False, coordinate_weights=WEIGHTS)
    assert planned_speed_mps(ConstantSpeedPlan(plan_speed).trajectory.numpy(), 0.1) == pytest.approx(plan_speed)
    assert (rolled.states[0].speed_mps - plan_speed).abs().min() > 1.0  # the recording never drives at 20 m/s
    for state in rolled.states[1:]:
        torch.testing.assert_close(state.speed_mps, torch.full_like(state.speed_mps, plan_speed))


@pytest.mark.parametrize("regime, reaches", [("urban-driver", True), ("ms-prediction", False)])
def test_gradient_through_time_reaches_the_first_plan_only_in_urban_driver(
    recording: Path, regime: str, reaches: bool
) -> None:
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL)
    rolled = unroll(
        model, first_batch(recording, STEPS), STEPS, differentiable=regime == "urban-driver", coordinate_weights=WEIGHTS
    )
    (gradient,) = torch.autograd.grad(rolled.plan_losses[-1], rolled.plans[0], allow_unused=True)
    if reaches:
        assert gradient is not None and gradient.abs().sum() > 0
    else:
        assert gradient is None, "ms-prediction detaches the state: the first plan is not in the last loss's graph"


@pytest.mark.parametrize("regime", REGIMES)
def test_each_regime_lowers_its_own_loss(recording: Path, regime: str) -> None:
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL)
    loss_fn = regime_loss(regime, STEPS, (1.0, 30.0, 300.0))
    batch = first_batch(recording, window_steps(regime, STEPS))

    def measured() -> float:
        torch.manual_seed(1)  # the same perturbations before and after (bc-perturb)
        with torch.no_grad():
            return loss_fn(model, batch, torch.device("cpu")).item()

    before = measured()
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for step in range(30):
        torch.manual_seed(100 + step)
        loss = loss_fn(model, batch, torch.device("cpu"))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    after = measured()
    assert math.isfinite(after) and after < 0.5 * before, (before, after)


def test_bc_perturb_learns_to_answer_the_lane_on_a_small_recording(recording: Path, tmp_path: Path) -> None:
    """200 steps of bc-perturb on one recorded episode, then the lane-keeping probe on other episodes of the
    suite: the plan answers an offset and a heading error from the lane by steering back (the expert's sign;
    the untrained network's gains are about 0). A network that cannot read the map from its polylines fails."""
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL)
    loss_fn = regime_loss("bc-perturb", 1, (1.0, 30.0, 300.0))
    dataset = VectorUnrollDataset(recording, 1)
    items = [dataset[i] for i in range(len(dataset))]
    train_batches(model, loss_fn, items, batches=200, lr=3e-3)
    checkpoint = tmp_path / "bc-perturb.safetensors"
    save_checkpoint(checkpoint, model, "vectorized", {})
    response = lane_keeping_response(NetworkPlanner(checkpoint, backend="torch"), episodes=3, seed=0)
    assert response.offset_gain < 0 and response.heading_gain_per_rad < -2.0, response


def test_regime_is_required_with_the_vectorized_network_and_only_there(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ValueError, match="regime"):
        TrainConfig(network="vectorized", out_dir=tmp_path)
    with pytest.raises(ValueError, match="regime"):
        TrainConfig(network="bcssn", regime="bc", out_dir=tmp_path)
    assert run_train(["--model", "vectorized", "--data", "a", "--val", "b", "--out", str(tmp_path / "r")]) == 2
    assert "--regime is required" in capsys.readouterr().out and not (tmp_path / "r").exists()


def test_train_command_runs_a_regime_and_resumes(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    common = tiny_train_argv("vectorized", recording, out, "dim=32", "heads=2")
    common += ["--regime", "urban-driver", "--unroll-steps", "3"]
    for extra in (["--epochs", "1"], ["--epochs", "2", "--resume"]):
        assert run_train(common + extra) == 0
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [1, 2]
    document = json.loads((out / "best.json").read_text())
    assert document["network"] == "vectorized" and document["training"]["regime"] == "urban-driver"


def plan_length_ratio_after_training(recording: Path, regime: str, batches: int, warm_start_steps: int) -> float:
    """Mean length at 1.2 s of the plans from every logged frame (open loop) over the logged ego's, after
    ``batches`` training batches of ``regime`` (unrolled STEPS frames) from one seed's initial network."""
    torch.manual_seed(0)
    model = create_network("vectorized", **SMALL)
    loss_fn = regime_loss(regime, STEPS, (1.0, 30.0, 300.0), warm_start_steps=warm_start_steps)
    windows = VectorUnrollDataset(recording, window_steps(regime, STEPS))
    train_batches(model, loss_fn, windows, batches, lr=1e-3)
    frames = next(iter(DataLoader(VectorUnrollDataset(recording, 1), batch_size=10_000)))
    model.eval()
    with torch.no_grad():
        plan = unroll(model, frames, 1, differentiable=False, coordinate_weights=WEIGHTS).plans[0]
    logged = frames["log_xy"][:, FUTURE_NUM_FRAMES].norm(dim=-1)
    return (plan[:, -1, :2].norm(dim=-1).mean() / logged.mean()).item()


@pytest.mark.parametrize("regime", ["ms-prediction", "urban-driver"])
@pytest.mark.slow
def test_the_unrolled_regimes_plan_as_far_as_the_log_after_a_short_training(recording: Path, regime: str) -> None:
    """From a cold start urban-driver's plan stays short (24 % of the log's length at 1.2 s after these 100
    batches), which in closed loop is a crawl. With the BC warm start (the first batches unrolled one step)
    the plan reaches the log's length and the unrolled batches after it do not shrink it again. Early in
    training plans overshoot (ms-prediction here 1.6x, BC 1.5x on three episodes after 100 batches): the
    bound above is loose, the one below is what this test is about."""
    ratio = plan_length_ratio_after_training(recording, regime, batches=100, warm_start_steps=60)
    assert 0.7 < ratio < 2.0, ratio
