"""History frames (issue 33): the per-world buffer, rasters in l5kit's history layout (against l5kit 1.5.0's own
rasters of the real sample), scene and episode starts, and scenes where only motion tells the answer."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from train_cli import run_train, tiny_train_argv

from model.data.l5kit_zarr import L5kitZarr
from model.data.samples import EgoSamples, history_frame_indices
from model.data.vector_dataset import VectorUnrollDataset
from model.data.vectorize import MAX_AGENTS, POINTS_PER_POLYLINE, world_polylines
from model.networks import create_network
from model.networks.checkpoint import read_checkpoint_info, save_checkpoint
from model.planners.base import HistoryRequest, PlanningInput, planner_history, planning_input
from model.planners.learned import NetworkPlanner
from model.planners.registry import make_planner
from model.raster import (
    DEFAULT_CONFIG,
    L5KIT_CONFIG,
    RasterConfig,
    present_channels,
    raster_config_from_spec,
    raster_spec,
    rasterize,
)
from model.scene import EMPTY_MAP, SceneFrame
from server.history import MAX_FRAMES_KEPT, HistoryBuffer
from server.pipeline import PlanningPipeline, StepRequest
from server.worlds import WorldState
from unity_protocol.messages import VehicleParams, WorldHello
from world.scenarios import SCENARIOS
from world.sim import MockWorld

# Made by bench/l5kit_reference.py with l5kit 1.5.0 (box_debug, --history-frames 10, --frames 0:236:7) from the
# real sample: 34 rasters, frames 0, 7, 14, .. so the scene's start (frame 0: no past; frame 7: 7 of 10) is in it.
L5KIT_HISTORY_REFERENCE = Path(__file__).parent / "data" / "l5kit_box_debug_history10.npz"
HISTORY10 = dataclasses.replace(L5KIT_CONFIG, history_num_frames=10)


def scene(time_s: float, ego_x_m: float, agents_x_m: list[float], track_ids: list[int] | None = None) -> SceneFrame:
    """The ego heading +x at (ego_x_m, 0) and 4.5 x 1.9 m cars on its lane at ``agents_x_m``."""
    count = len(agents_x_m)
    return SceneFrame(
        ego_xy_m=np.array([ego_x_m, 0.0]),
        ego_yaw_rad=0.0,
        ego_extent_m=np.array([4.5, 1.9]),
        ego_velocity_mps=np.zeros(2),
        agents_xy_m=np.stack([np.array(agents_x_m, dtype=np.float64), np.zeros(count)], axis=-1),
        agents_yaw_rad=np.zeros(count),
        agents_extent_m=np.tile([4.5, 1.9], (count, 1)),
        agents_velocity_mps=np.zeros((count, 2)),
        agents_class=np.zeros(count, dtype=np.int64),
        agents_track_id=np.array(track_ids if track_ids is not None else list(range(count)), dtype=np.int64),
        sim_time_s=time_s,
    )


def iou(a: np.ndarray, b: np.ndarray) -> float:
    mine, theirs = a > 127, b > 127
    union = np.logical_or(mine, theirs).sum()
    return float(np.logical_and(mine, theirs).sum() / union) if union else 1.0


# the buffer --------------------------------------------------------------------------------------------------


def test_the_buffer_gives_the_frames_asked_for_and_none_before_the_episode_start():
    buffer = HistoryBuffer()
    pasts = [buffer.observe(scene(0.1 * i, float(i), []), 4, 1) for i in range(6)]
    assert pasts[0] == (None, None, None, None), "nothing observed before the first step"
    assert [f.sim_time_s if f else None for f in pasts[2]] == pytest.approx([0.1, 0.0, None, None])
    assert [f.sim_time_s for f in pasts[5] if f] == pytest.approx([0.4, 0.3, 0.2, 0.1]), "newest first"


def test_the_history_step_is_in_l5kits_frames_whatever_the_worlds_step_rate():
    buffer = HistoryBuffer()
    for i in range(41):  # a 20 Hz world: 2 s
        past = buffer.observe(scene(0.05 * i, float(i), []), 3, 2)
    assert [f.sim_time_s for f in past if f] == pytest.approx([1.8, 1.6, 1.4])
    skipping = HistoryBuffer()
    for time_s in (0.0, 0.1, 0.4, 0.5):  # a world that skipped 0.2 and 0.3
        past = skipping.observe(scene(time_s, 0.0, []), 4, 1)
    assert [f.sim_time_s if f else None for f in past] == pytest.approx([0.4, None, None, 0.1])


def test_the_buffer_is_bounded_and_forgets_a_past_the_world_stepped_back_from():
    buffer = HistoryBuffer()
    for i in range(5 * MAX_FRAMES_KEPT):
        buffer.observe(scene(0.01 * i, 0.0, []), 2, 1)
    assert len(buffer) <= 0.25 / 0.01 + 2, "frames older than the longest history (+ half a frame) are dropped"
    fast = HistoryBuffer()
    for i in range(5 * MAX_FRAMES_KEPT):
        fast.observe(scene(1e-4 * i, 0.0, []), 50, 10)
    assert len(fast) == MAX_FRAMES_KEPT
    back = HistoryBuffer()
    for i in range(10):
        back.observe(scene(0.1 * i, 0.0, []), 3, 1)
    past = back.observe(scene(0.8, 1.0, []), 3, 1)  # the world stepped back to 0.8 s (0.5 s was dropped already)
    assert [f.sim_time_s if f else None for f in past] == pytest.approx([0.7, 0.6, None])
    (previous,) = back.observe(scene(0.9, 0.0, []), 1, 1)
    assert previous is not None and previous.ego_xy_m[0] == 1.0, "the frame observed again replaced the old one"


def test_a_worlds_history_starts_afresh_with_each_episodes_map_and_with_a_hello():
    state = WorldState(hello=WorldHello(world_id="w", instance_id="a"))  # what every hello registers
    assert len(state.history) == 0
    state.history.observe(scene(0.0, 0.0, []), 2, 1)
    assert len(state.history) == 1
    state.start_episode(1, EMPTY_MAP)
    assert len(state.history) == 0


# planners declare their history -----------------------------------------------------------------------------


class RasterPlanner:
    name = "raster"
    needs_raster = True

    def __init__(self, config: RasterConfig, history: HistoryRequest | None = None) -> None:
        self.raster_config = config
        if history is not None:
            self.history = history

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        return np.zeros((len(batch), 12, 3))


def test_a_planner_gets_the_history_it_declares_or_its_raster_draws():
    assert planner_history(RasterPlanner(DEFAULT_CONFIG)) == HistoryRequest(0, 1)
    drawn = RasterConfig(history_num_frames=5, history_step_size=2)
    assert planner_history(RasterPlanner(drawn)) == HistoryRequest(5, 2)
    with pytest.raises(TypeError, match="draws"):
        planner_history(RasterPlanner(drawn, HistoryRequest(3, 1)))

    class Vectorized:
        name, needs_raster, history = "v", False, HistoryRequest(9, 1)

    assert planner_history(Vectorized()) == HistoryRequest(9, 1)


def test_a_worlds_history_0_raster_is_replaced_by_one_drawn_with_the_history():
    planner = RasterPlanner(RasterConfig(history_num_frames=2))
    sent = np.zeros((224, 224, 5), dtype=np.float32)  # what a world may send: the wire's history-0 shape
    past = (scene(0.1, -1.0, [5.0]),)
    item = planning_input(planner, scene(0.2, 0.0, [6.0]), EMPTY_MAP, raster=sent, history=past)
    assert item.raster is not None and item.raster.shape == (224, 224, 9) and item.raster[..., 1].any()
    own = planning_input(RasterPlanner(DEFAULT_CONFIG), scene(0.2, 0.0, [6.0]), EMPTY_MAP, raster=sent)
    assert own.raster is sent, "a history-0 planner still plans on the world's raster"


def test_dagger_refuses_history_it_cannot_collect(tmp_path, capsys):
    argv = tiny_train_argv("bcssn", tmp_path / "none.zarr", tmp_path / "run")
    assert run_train([*argv, "--dagger-rounds", "1", "--history-frames", "2"]) == 2
    assert "--history-frames" in capsys.readouterr().out


def test_raster_specs_record_the_history_and_old_specs_read_as_history_zero():
    config = RasterConfig(style="l5kit", history_num_frames=3, history_step_size=2)
    spec = raster_spec(config)
    assert spec["channels"][:4] == ["agents", "agents_t-2", "agents_t-4", "agents_t-6"]
    assert len(spec["channels"]) == config.num_channels == 2 * 4 + 3
    assert raster_config_from_spec(spec, "test") == config
    old = {k: v for k, v in raster_spec(DEFAULT_CONFIG).items() if not k.startswith("history")}
    assert raster_config_from_spec(old, "old") == DEFAULT_CONFIG
    with pytest.raises(ValueError, match="channels"):
        raster_config_from_spec({**spec, "history_num_frames": 2}, "mixed")


# l5kit's layout and sampling --------------------------------------------------------------------------------


def test_history_rasters_equal_l5kits_own_on_the_real_sample(l5kit_sample_path):
    reference = np.load(L5KIT_HISTORY_REFERENCE)
    assert int(reference["history_num_frames"]) == 10
    samples = EgoSamples(L5kitZarr(l5kit_sample_path), HISTORY10)
    ours = np.stack([samples[int(i)]["image"][..., :22] for i in reference["frame_index"]])
    ours_u8 = np.round(ours * 255).astype(np.uint8)
    scores = {
        name: iou(ours_u8[..., c], reference["image"][..., c]) for c, name in enumerate(HISTORY10.channel_names[:22])
    }
    assert min(scores.values()) >= 0.95, scores


def test_a_scene_start_has_only_the_frames_that_exist(l5kit_sample_path):
    samples = EgoSamples(L5kitZarr(l5kit_sample_path), HISTORY10)
    first, seventh = samples[0], samples[7]
    boxes = {0: first["image"], 7: seventh["image"]}
    assert first["history_availabilities"].tolist() == [0.0] * 10
    assert seventh["history_availabilities"].tolist() == [1.0] * 7 + [0.0] * 3
    for frame, image in boxes.items():
        ego_drawn = [bool(image[..., 11 + j].any()) for j in range(11)]
        assert ego_drawn == [True] * (frame + 1) + [False] * (10 - frame), f"frame {frame}"
        assert not image[..., frame + 1 : 11].any(), "no agents before the scene's first frame"
    frames, available = history_frame_indices(20, 15, 4, 2)
    assert frames == [18, 16]
    assert available.tolist() == [1.0, 1.0, 0.0, 0.0]


def test_the_history_0_channels_of_a_history_raster_are_the_history_0_raster(l5kit_sample_path):
    data = L5kitZarr(l5kit_sample_path)
    history = [data.scene_frame(i) for i in (99, 98)]
    with_history = rasterize(data.scene_frame(100), EMPTY_MAP, RasterConfig(history_num_frames=2), history=history)
    assert with_history.shape == (224, 224, 9)
    np.testing.assert_array_equal(present_channels(with_history), rasterize(data.scene_frame(100), EMPTY_MAP))
    assert not np.array_equal(with_history[..., 1], with_history[..., 0]), "the past frame's agents moved"


# motion is all that tells the answer ------------------------------------------------------------------------


def served_raster(frames: list[SceneFrame], config: RasterConfig) -> np.ndarray:
    """The last frame's raster as the server makes it: each frame through one world's buffer, then rendered."""
    buffer, planner = HistoryBuffer(), RasterPlanner(config)
    request = planner_history(planner)
    for frame in frames:
        item = planning_input(planner, frame, EMPTY_MAP, history=buffer.observe(frame, *dataclasses.astuple(request)))
    assert item.raster is not None
    return item.raster


def column_centre(channel: np.ndarray) -> float:
    cols = np.indices(channel.shape)[1]
    return float((cols * channel).sum() / channel.sum())


def drive(ego_speed_mps: float, agent_x_m, steps: int = 11) -> list[SceneFrame]:
    """1 s at 10 Hz of the ego at ``ego_speed_mps`` and one car whose position at time t is ``agent_x_m(t)``."""
    return [scene(0.1 * i, ego_speed_mps * 0.1 * i, [agent_x_m(0.1 * i)]) for i in range(steps)]


@pytest.mark.parametrize(
    ("case", "agent_x_m", "same_gap_x_m"),
    [
        # a car 5 m behind at 1 s, closing at 15 m/s on the ego's 10; beside it one that keeps its 5 m gap
        ("closing from behind", lambda t: 15.0 * t - 10.0, lambda t: 10.0 * t - 5.0),
        # a lead car 10 m ahead at 1 s that braked from 20 m/s to 10 m/s; beside it one at 10 m/s all along
        ("lead braking", lambda t: 5.0 + 20.0 * t - 5.0 * t * t, lambda t: 10.0 * t + 10.0),
    ],
)
def test_only_the_history_raster_tells_a_changing_gap_from_a_steady_one(case, agent_x_m, same_gap_x_m):
    history = RasterConfig(history_num_frames=10)
    changing, steady = drive(10.0, agent_x_m), drive(10.0, same_gap_x_m)
    assert changing[-1].agents_xy_m == pytest.approx(steady[-1].agents_xy_m), "the same scene now"
    np.testing.assert_array_equal(served_raster(changing, DEFAULT_CONFIG), served_raster(steady, DEFAULT_CONFIG))
    moving, still = served_raster(changing, history), served_raster(steady, history)
    np.testing.assert_array_equal(moving[..., 0], still[..., 0])  # the current frames agree
    # In the second to the present frame (channel agents_t-10 is 1 s ago) the closing car covered 15 m, the braking
    # one 15 m (it was faster), either steady one 10 m.
    back_px = column_centre(moving[..., 0]) - column_centre(moving[..., 10])
    steady_back_px = column_centre(still[..., 0]) - column_centre(still[..., 10])
    expected_px = (agent_x_m(1.0) - agent_x_m(0.0)) / 0.5
    assert back_px == pytest.approx(expected_px, abs=0.1), case
    assert steady_back_px == pytest.approx(10.0 / 0.5, abs=0.1)
    assert back_px > steady_back_px + 8, f"{case}: the past frame shows the car's motion"
    # and the ego's own past: 10 m behind its current box, 20 px, in both
    assert column_centre(moving[..., 11]) - column_centre(moving[..., 21]) == pytest.approx(20.0, abs=0.1)


# the server's path ------------------------------------------------------------------------------------------


class Spy:
    """Stands still, and keeps what it was given."""

    def __init__(self, history: HistoryRequest, raster: RasterConfig | None) -> None:
        self.name, self.history, self.needs_raster = "spy", history, raster is not None
        if raster is not None:
            self.raster_config = raster
        self.seen: list[PlanningInput] = []

    def plan(self, batch: list[PlanningInput]) -> np.ndarray:
        self.seen.extend(batch)
        return np.zeros((len(batch), 12, 3))


@pytest.mark.parametrize("raster", [None, RasterConfig(history_num_frames=2)])
def test_the_pipeline_gives_a_planner_its_worlds_past(raster):
    world, spy, buffer = MockWorld(), Spy(HistoryRequest(2, 1), raster), HistoryBuffer()
    world.reset(next(iter(SCENARIOS)), 0, 0)
    pipeline = PlanningPipeline(spy)
    for _ in range(4):
        request = StepRequest(world.observation("w"), world.road_map, VehicleParams(), history=buffer)
        (result,) = pipeline.plan_batch([request])
        world.apply(result.action)
    assert spy.seen[0].history == (None, None)
    assert [f.sim_time_s for f in spy.seen[3].history if f] == pytest.approx([0.2, 0.1])
    assert spy.seen[3].history[0] is spy.seen[2].scene, "the world's own observed scene, not a reconstruction"
    if raster is not None:
        now, early = spy.seen[3].raster, spy.seen[1].raster
        assert now is not None and early is not None and now.shape == (224, 224, 9)
        assert now[..., 4].any() and not early[..., 5].any()  # ego_t-1 at step 3; no ego_t-2 at step 1


# the vectorized network's agent histories -------------------------------------------------------------------


def test_agent_histories_are_the_observed_states_masked_where_not_observed():
    # agent 7 observed now and 0.1 s ago, agent 8 only now; frames 0.3 s and earlier do not exist
    now = scene(0.2, 0.0, [10.0, 20.0], track_ids=[7, 8])
    history = (scene(0.1, 0.0, [5.0], track_ids=[7]), scene(0.0, 0.0, [30.0], track_ids=[9]))
    observed = world_polylines(now, EMPTY_MAP, np.zeros(2), history=history)
    assert observed.point_mask[0].tolist() == [1.0, 1.0] + [0.0] * (POINTS_PER_POLYLINE - 2)
    assert observed.point_mask[1].tolist() == [1.0] + [0.0] * (POINTS_PER_POLYLINE - 1)
    assert observed.points[0, :2, 0].tolist() == [10.0, 5.0], "its real past position, not an extrapolation"
    assert not observed.points[1, 1:].any(), "points not observed stay zero"
    extrapolated = world_polylines(now, EMPTY_MAP, np.zeros(2))
    assert extrapolated.point_mask[:2].all() and extrapolated.points[0, 1, 0] == 10.0  # its velocity is zero


def test_vector_training_items_read_the_logged_past_with_l5kits_scene_start_rule(l5kit_sample_path):
    observed = VectorUnrollDataset(l5kit_sample_path, agent_history="observed")
    extrapolated = VectorUnrollDataset(l5kit_sample_path, agent_history="constant-velocity")
    start, later = observed[0], observed[100]
    assert start["point_mask"][0, :MAX_AGENTS, 1:].sum() == 0, "no agent has a past at the scene's first frame"
    assert later["point_mask"][0, :MAX_AGENTS, 1:].sum() > 0
    assert not torch.equal(later["points"], extrapolated[100]["points"])
    assert torch.equal(later["points"][0, :, 0], extrapolated[100]["points"][0, :, 0]), "the present is the same"


def test_a_vectorized_checkpoint_says_which_agent_histories_it_was_trained_on(tmp_path):
    network = create_network("vectorized", dim=16, local_layers=1, heads=2)
    old, new = tmp_path / "old.safetensors", tmp_path / "new.safetensors"
    save_checkpoint(old, network, "vectorized", {})  # written as before: constant velocity
    save_checkpoint(new, network, "vectorized", {}, input_extra={"agent_history": "observed"})
    assert planner_history(NetworkPlanner(old, backend="torch")) == HistoryRequest(0, 1)
    served = NetworkPlanner(new, backend="torch")
    assert planner_history(served) == HistoryRequest(POINTS_PER_POLYLINE - 1, 1)
    now = scene(0.2, 0.0, [10.0], track_ids=[7])
    moving = planning_input(served, now, EMPTY_MAP, history=(scene(0.1, 0.0, [2.0], track_ids=[7]),))
    parked = planning_input(served, now, EMPTY_MAP, history=(scene(0.1, 0.0, [10.0], track_ids=[7]),))
    assert not np.array_equal(served.plan([moving]), served.plan([parked])), "the network sees the agent's past"


# train with history, serve with no flag ---------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.usefixtures("one_thread")
def test_train_with_history_writes_a_checkpoint_the_server_serves_with_no_flag(l5kit_sample_path, tmp_path):
    out = tmp_path / "run"
    tiny = ("stage_depths=[1,1,1,1]", "stage_channels=[16,16,32,32]", "stage_heads=[1,1,2,2]")
    argv = tiny_train_argv("bcssn", l5kit_sample_path, out, *tiny)
    assert run_train([*argv, "--epochs", "1", "--history-frames", "3", "--history-step", "2"]) == 0
    checkpoint = out / "best.safetensors"
    config = read_checkpoint_info(checkpoint).raster_config()
    assert (config.history_num_frames, config.history_step_size, config.num_channels) == (3, 2, 11)
    planner = make_planner("bcssn", checkpoint)  # as `serve --planner bcssn --checkpoint` builds it
    assert planner_history(planner) == HistoryRequest(3, 2)
    world, buffer = MockWorld(), HistoryBuffer()
    world.reset(next(iter(SCENARIOS)), 0, 0)
    pipeline = PlanningPipeline(planner)
    results = []
    for _ in range(5):
        request = StepRequest(world.observation("w"), world.road_map, VehicleParams(), history=buffer)
        (result,) = pipeline.plan_batch([request])
        results.append(result)
        world.apply(result.action)
    assert results[4].raster is not None and results[4].raster.shape == (224, 224, 11)
    ego = results[4].raster[..., 4:8]
    assert [bool(ego[..., j].any()) for j in range(4)] == [True, True, True, False], "0.2 and 0.4 s ago, not 0.6 s"
    assert len(results[4].action.trajectory_ego) == 12  # the network planned on them (an Action is finite)
