"""``PlannerRuntime``: how a network planner runs (threads, device, micro-batches, ONNX Runtime's spinning, the
ONNX export cache). Library code takes it as an argument and reads no environment; the commands build it from
their settings (``make_planner(..., runtime=...)``).
"""

import re
from pathlib import Path
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from model.files import DEFAULT_CACHE_DIR

_DEVICE_PATTERN = re.compile(r"cpu|cuda(:\d{1,2})?|mps")

# On the CPU a raster network's time per sample grows with the batch once its activations leave the caches:
# BCSSN on ONNX Runtime at one thread, 64 rasters run whole took 1.1x to 3.1x their time in calls of 2, 16
# rasters 0.9x to 1.3x (three runs on the loaded 2-core machine, the last two bench/bench_micro_batch.py).
DEFAULT_MICRO_BATCH = 2


def check_device_name(name: str) -> str:
    """``name`` if it is a device a network planner can be asked to run on: cpu, cuda, cuda:N or mps."""
    if not _DEVICE_PATTERN.fullmatch(name):
        raise ValueError(f"{name[:40]!r} is not a planner device: cpu, cuda, cuda:N or mps")
    return name


class PlannerRuntime(BaseModel):
    """How a network planner (torch or ONNX Runtime) runs; the rule-based planners ignore it.

    - ``threads``: intra-op threads of torch or ONNX Runtime (a count, >= 1); None: the backend's default (all
      cores). ``eval`` and ``demo`` give their server the cores the world processes leave.
    - ``device``: cpu (the default: ONNX Runtime), cuda, cuda:N or mps (torch, whole batches).
    - ``micro_batch``: rasters per forward call on the CPU (a batch is planned in chunks of it), >= 1.
    - ``spinning``: whether ONNX Runtime's intra-op threads spin-wait for work between runs (True, its default)
      or sleep (for a machine where the planner's threads share cores with other work between its bursts).
      Only matters with more than one thread; on the 2-core machine, at 2 threads and 4 worlds, sleeping
      measured 0.88x and 1.03x of spinning (bench/bench_eval.py against a tree that spins): no gain.
    - ``cache_dir``: directory of the ONNX exports of checkpoints (``cache_dir/onnx/<digest>.onnx``); exporting
      takes seconds to a minute, every later load of the same checkpoint reads the file.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    threads: int | None = Field(
        None, ge=1, description="intra-op threads of the planner's backend (default: the backend's, all cores)"
    )
    device: Annotated[str, AfterValidator(check_device_name)] = Field(
        "cpu", description="planner device: cpu (ONNX Runtime), cuda, cuda:N or mps (torch, whole batches)"
    )
    micro_batch: int = Field(
        DEFAULT_MICRO_BATCH, ge=1, description="rasters per forward call on the CPU (a batch runs in chunks of it)"
    )
    spinning: bool = Field(
        True, description="ONNX Runtime's intra-op threads spin-wait between runs (False: they sleep)"
    )
    cache_dir: Path = Field(
        DEFAULT_CACHE_DIR, description="directory of the cached ONNX exports of checkpoints (cache_dir/onnx/)"
    )


DEFAULT_RUNTIME = PlannerRuntime()
