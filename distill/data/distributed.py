"""Work under ``torchrun``: process group set-up, reductions and gathers across ranks, for
training (DDP), labelling (``distill label``) and evaluation (``distill eval``).

Without ``WORLD_SIZE`` > 1 in the environment everything runs in one process and these
helpers are no-ops, so the same trainer code serves both.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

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


def rank_device(device: str, local_rank: int | None) -> str:
    """A device for this process: plain ``cuda`` becomes ``cuda:<local rank>`` under
    torchrun (``local_rank`` not None), so each rank works on its own GPU; anything else
    stays as given."""
    return f"cuda:{local_rank}" if device == "cuda" and local_rank is not None else device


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


def broadcast_object(obj: Any, info: DistInfo) -> Any:
    if not info.enabled:
        return obj
    box = [obj]
    torch.distributed.broadcast_object_list(box, src=0)
    return box[0]


def gather_objects(obj: Any, info: DistInfo) -> list[Any]:
    """Every rank's ``obj`` (picklable), in rank order, on every rank."""
    if not info.enabled:
        return [obj]
    out: list[Any] = [None] * info.world_size
    torch.distributed.all_gather_object(out, obj)
    return out


def broadcast_buffers(model: torch.nn.Module, info: DistInfo) -> None:
    """Norm statistics drift apart across ranks (each updates them with its own batches)."""
    if info.enabled:
        for t in model.buffers():
            torch.distributed.broadcast(t, src=0)


def all_agree(flag: torch.Tensor, info: DistInfo) -> bool:
    """True when the flag holds on every rank (all must skip together, or DDP deadlocks)."""
    f = flag.to(torch.float32).reshape(1)
    if info.enabled:
        torch.distributed.all_reduce(f, op=torch.distributed.ReduceOp.MIN)
    return bool(f.item() > 0)


def mean_over_ranks(terms: dict[str, float], info: DistInfo) -> dict[str, float]:
    keys = sorted(terms)
    v = torch.tensor([terms[k] for k in keys], dtype=torch.float64)
    torch.distributed.all_reduce(v, op=torch.distributed.ReduceOp.SUM)
    return {k: float(x) / info.world_size for k, x in zip(keys, v.tolist(), strict=True)}


def ddp_weight_difference(model: torch.nn.Module, info: DistInfo) -> float | None:
    """Largest difference of any weight from rank 0's, over all ranks (0.0 when DDP kept
    them in step; None without DDP). Cheap, once per run."""
    if not info.enabled:
        return None
    flat = torch.cat([p.detach().float().reshape(-1) for p in model.parameters()])
    ref = flat.clone()
    torch.distributed.broadcast(ref, src=0)
    diff = (flat - ref).abs().max()
    torch.distributed.all_reduce(diff, op=torch.distributed.ReduceOp.MAX)
    return float(diff)
