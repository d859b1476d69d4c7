"""``--planner onnx``: any model with l5kit's raster planner signature on ONNX Runtime. Hand-built ONNX graphs
check the signature errors, the output ordering and fixed-batch models; our own export of the shipped BCSSN
drives the same episodes as ``--planner bcssn``."""

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper
from pydantic import ValidationError
from test_planners import ROUTE_MAP, _scene

from model.planners.base import PlanningInput, planning_input
from model.planners.onnx import OnnxRasterPlanner, OnnxSignatureError, cpu_session_options
from model.planners.registry import make_planner
from model.planners.runtime import PlannerRuntime

pytestmark = [
    pytest.mark.usefixtures("one_thread"),
    # the hand-built models carry no metadata: read in the default raster style, with a warning (tested below)
    pytest.mark.filterwarnings("ignore:.*does not record its raster style"),
]

RASTER = (224, 224, 5)


def tiny_model(
    path: Path,
    input_shape=("N", 5, 224, 224),
    dtype=TensorProto.FLOAT,
    output_shape=("N", 36),
    extra_output: bool = False,
    bias: np.ndarray | None = None,
) -> Path:
    """x -> mean over H, W -> (N, C) @ W + b -> reshape to ``output_shape``; W[c] = c + 1 per output,
    so each output is b + sum_c (c + 1) * mean(channel c)."""
    channels = input_shape[1]
    numpy_type = helper.tensor_dtype_to_np_dtype(dtype)
    weights = np.repeat(np.arange(1, channels + 1, dtype=numpy_type)[:, None], 36, axis=1)
    bias = np.zeros(36, numpy_type) if bias is None else bias.astype(numpy_type)
    out_dims = [-1 if isinstance(d, str) else d for d in output_shape]
    nodes = [
        helper.make_node("ReduceMean", ["x"], ["pooled"], axes=[2, 3]),
        helper.make_node("Flatten", ["pooled"], ["flat"]),
        helper.make_node("MatMul", ["flat", "w"], ["mm"]),
        helper.make_node("Add", ["mm", "b"], ["flat36"]),
        helper.make_node("Reshape", ["flat36", "shape"], ["y"]),
    ]
    outputs = [helper.make_tensor_value_info("y", dtype, list(output_shape))]
    if extra_output:
        nodes.append(helper.make_node("Identity", ["flat36"], ["second"]))
        outputs.append(helper.make_tensor_value_info("second", dtype, ["N", 36]))
    graph = helper.make_graph(
        nodes,
        "tiny",
        [helper.make_tensor_value_info("x", dtype, list(input_shape))],
        outputs,
        [
            numpy_helper.from_array(weights, "w"),
            numpy_helper.from_array(bias, "b"),
            numpy_helper.from_array(np.array(out_dims, np.int64), "shape"),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def batch_of(rasters: list[np.ndarray]) -> list[PlanningInput]:
    return [PlanningInput(_scene(10.0), ROUTE_MAP, raster.astype(np.float32)) for raster in rasters]


def test_the_36_outputs_are_x_y_yaw_per_waypoint_and_the_batch_is_one_run(tmp_path):
    bias = np.stack([np.arange(12), -np.arange(12), 0.01 * np.arange(12)], axis=1).reshape(36)  # l5kit's order
    planner = make_planner("onnx", tiny_model(tmp_path / "flat.onnx", bias=bias))
    plans = planner.plan(batch_of([np.zeros(RASTER), np.ones(RASTER)]))
    assert plans.shape == (2, 12, 3) and plans.dtype == np.float64
    np.testing.assert_allclose(plans[0], bias.reshape(12, 3), atol=1e-6)
    np.testing.assert_allclose(plans[1], bias.reshape(12, 3) + 15.0, atol=1e-5)  # sum over c of (c + 1) * 1
    assert planner.name == "onnx:flat"


def test_a_model_without_our_metadata_is_served_default_rasters_with_a_warning(tmp_path):
    from model.planners.base import planner_raster_config
    from model.raster import DEFAULT_CONFIG

    with pytest.warns(UserWarning, match=r"foreign\.onnx does not record its raster style"):
        planner = OnnxRasterPlanner(tiny_model(tmp_path / "foreign.onnx"))
    assert planner_raster_config(planner) == DEFAULT_CONFIG


def test_a_fixed_batch_model_is_run_in_chunks_padded_at_the_end(tmp_path):
    planner = OnnxRasterPlanner(
        tiny_model(tmp_path / "fixed.onnx", input_shape=(2, 5, 224, 224), output_shape=(2, 12, 3))
    )
    rasters = [np.full(RASTER, value, np.float32) for value in (0.25, 0.5, 0.75)]  # exact in float32
    plans = planner.plan(batch_of(rasters))
    np.testing.assert_allclose(plans[:, 0, 0], [3.75, 7.5, 11.25], rtol=1e-6)


@pytest.mark.parametrize("micro_batch", [1, 2, 4, 9])
def test_a_batch_runs_in_micro_batches_in_order_and_whole(tmp_path, micro_batch):
    planner = OnnxRasterPlanner(tiny_model(tmp_path / "dynamic.onnx"), PlannerRuntime(micro_batch=micro_batch))
    values = [0.25 * k for k in range(5)]  # exact in float32; 5 is no multiple of 2 or 4: a partial last chunk
    plans = planner.plan(batch_of([np.full(RASTER, value, np.float32) for value in values]))
    np.testing.assert_allclose(plans[:, 0, 0], [15.0 * value for value in values], rtol=1e-6)


@pytest.mark.parametrize(("runtime", "entry"), [(PlannerRuntime(), "1"), (PlannerRuntime(spinning=False), "0")])
def test_onnx_runtime_threads_spin_between_runs_unless_asked_to_sleep(runtime, entry):
    options = cpu_session_options(threads=2, spinning=runtime.spinning)
    assert options.intra_op_num_threads == 2
    assert options.get_session_config_entry("session.intra_op.allow_spinning") == entry


@pytest.mark.parametrize(
    ("field", "value"), [("micro_batch", 0), ("micro_batch", -2), ("threads", 0), ("device", "gpu"), ("spinning", "x")]
)
def test_a_bad_runtime_setting_is_refused_by_name(field, value):
    with pytest.raises(ValidationError, match=field):
        PlannerRuntime(**{field: value})


@pytest.mark.parametrize(
    "kwargs, differences",
    [
        (dict(input_shape=("N", 3, 224, 224)), ["input 'x' has shape ['N', 3, 224, 224], expected ['N', 5, 224, 224]"]),
        (
            dict(dtype=TensorProto.DOUBLE),
            [
                "input 'x' is tensor(double), expected tensor(float)",
                "output 'y' is tensor(double), expected tensor(float)",
            ],
        ),
        (dict(output_shape=("N", 12, 2)), ["output 'y' has shape ['N', 12, 2], expected ['N', 36] or ['N', 12, 3]"]),
        (dict(extra_output=True), ["2 outputs ['y', 'second'], expected 1"]),
        (dict(input_shape=(4, 5, 224, 224), output_shape=(2, 36)), ["input batch 4 but output batch 2"]),
    ],
)
def test_the_signature_is_checked_on_load_naming_each_difference(tmp_path, kwargs, differences):
    path = tiny_model(tmp_path / "wrong.onnx", **kwargs)
    with pytest.raises(OnnxSignatureError) as refused:
        make_planner("onnx", path)
    message = str(refused.value)
    assert message.startswith(f"{path} is not an l5kit raster planner (float32 N x 5 x 224 x 224 in")
    assert all(difference in message for difference in differences), message


def test_a_missing_file_says_how_to_make_one_and_a_broken_one_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="bcssn-sim export --onnx"):
        make_planner("onnx", tmp_path / "absent.onnx")
    (tmp_path / "garbage.onnx").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="ONNX Runtime cannot load .*garbage.onnx"):
        make_planner("onnx", tmp_path / "garbage.onnx")


@pytest.fixture(scope="module")
def exported_bcssn(tmp_path_factory) -> Path:
    """The shipped BCSSN through ``bcssn-sim export``'s own function."""
    from model.networks import load_checkpoint
    from model.networks.onnx_export import checkpoint_metadata, export_onnx
    from model.planners.learned import default_checkpoint_path

    model, info = load_checkpoint(default_checkpoint_path())
    return export_onnx(model, tmp_path_factory.mktemp("onnx") / "bcssn.onnx", checkpoint_metadata(info))


@pytest.mark.slow
def test_our_export_plans_as_the_bcssn_planner(exported_bcssn):
    from bridge.convert import road_map_from_message
    from world.loop import LOCAL_WORLD_ID
    from world.sim import MockWorld

    bcssn, onnx_planner = make_planner("bcssn"), make_planner("onnx", exported_bcssn)
    world = MockWorld()
    world.reset("cut_in", 3, 0)
    road_map = road_map_from_message(world.map_message(LOCAL_WORLD_ID))
    batch = [planning_input(bcssn, world.scene(), road_map)]
    plans_torch, plans_onnx = bcssn.plan(batch), onnx_planner.plan(batch)
    assert np.abs(plans_onnx - plans_torch).max() < 1e-4 and np.abs(plans_torch).max() > 1.0


@pytest.mark.slow
def test_our_export_drives_the_same_episodes_as_bcssn(exported_bcssn):
    """Not bit-identical (ONNX Runtime and torch round differently, ~1e-6 m per plan): the same steps and
    collisions, miles within 0.1 % (the kernels, and so the rounding, depend on the CPU).
    bench/bench_onnx_parity.py measures how often outcomes differ."""
    from world.loop import run_local_episode
    from world.sim import MockWorld

    bcssn, onnx_planner = make_planner("bcssn"), make_planner("onnx", exported_bcssn)
    for episode_id, (scenario, seed) in enumerate([("lead_brake", 1)]):
        expected = run_local_episode(MockWorld(), bcssn, scenario, seed, episode_id)
        actual = run_local_episode(MockWorld(), onnx_planner, scenario, seed, episode_id)
        assert (actual.steps, actual.collisions) == (expected.steps, expected.collisions)
        assert actual.miles == pytest.approx(expected.miles, rel=1e-3)
