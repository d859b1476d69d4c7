"""Process-group setup for ``torchrun``: one process per GPU (nccl) or per CPU worker (gloo)."""

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Runtime:
    """Where this process trains: its rank among ``world_size`` and its device."""

    rank: int
    world_size: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def init_runtime(device: str = "auto") -> Runtime:
    """Read torchrun's RANK / WORLD_SIZE / LOCAL_RANK; join the process group when WORLD_SIZE > 1.

    ``device``: "auto" (CUDA when present), "cpu" or "cuda".
    """
    use_cuda = torch.cuda.is_available() if device == "auto" else device.startswith("cuda")
    # The one environment model/ reads: torchrun's documented contract with the processes it starts (a third
    # party's knob, not a setting of ours; tests/test_structure.py allows it here only).
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if use_cuda:
        torch.cuda.set_device(local_rank)
    target = torch.device("cuda", local_rank) if use_cuda else torch.device("cpu")
    if world_size > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo", rank=rank, world_size=world_size)
    return Runtime(rank=rank, world_size=world_size, device=target)


def finish(runtime: Runtime) -> None:
    """Wait for every rank: rank 0 is still writing its last checkpoint when the others are done, and
    a rank that tears its gloo connections down under a peer's feet gets aborted (std::terminate)."""
    if runtime.distributed:
        dist.barrier()


def shutdown(runtime: Runtime) -> None:
    if runtime.distributed and dist.is_initialized():
        dist.destroy_process_group()


def sum_across(runtime: Runtime, values: list[float]) -> list[float]:
    """Element-wise sum of ``values`` over all ranks (identity when not distributed)."""
    if not runtime.distributed:
        return values
    tensor = torch.tensor(values, dtype=torch.float64, device=runtime.device)
    dist.all_reduce(tensor)
    return tensor.tolist()


def max_across(runtime: Runtime, value: float) -> float:
    """The largest ``value`` of all ranks, on every rank (so all take the same decision)."""
    if not runtime.distributed:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=runtime.device)
    dist.all_reduce(tensor, op=dist.ReduceOp.MAX)
    return tensor.item()
