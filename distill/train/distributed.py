"""Distributed training under ``torchrun``: process group set-up and metric reduction.

Without ``WORLD_SIZE`` > 1 in the environment everything runs in one process and these
helpers are no-ops, so the same trainer code serves both.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        """Rank 0: the process that logs and writes checkpoints."""
        return self.rank == 0


def setup(device_kind: str) -> DistInfo:
    """Join the ``torchrun`` process group (gloo on the CPU, nccl on CUDA) if there is one."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device_kind == "cuda" else "gloo")
    info = DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", 0)))
    if device_kind == "cuda":
        torch.cuda.set_device(info.local_rank)
    return info


def cleanup(info: DistInfo) -> None:
    if info.enabled and dist.is_initialized():
        dist.destroy_process_group()


def all_reduce_sum(vec: np.ndarray, info: DistInfo) -> np.ndarray:
    """Element-wise sum of a float64 vector over ranks (metric sums, counts)."""
    if not info.enabled:
        return np.asarray(vec, np.float64)
    t = torch.as_tensor(np.asarray(vec, np.float64))
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.numpy()


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()
