"""Which device and which precision a training run uses (``trainer.device``,
``trainer.precision``): ``auto`` is CUDA where there is one; on the CPU, bf16 autocast only
where the CPU has bf16 instructions, because torch emulates it elsewhere, several times
slower than fp32 (benchmarks/bench_train.py, docs/training.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from distill.config import ConfigError


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"trainer.device={name}: CUDA is not available on this machine")
    return dev


def cpu_has_bf16(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether the CPU has bf16 instructions (AVX512-BF16 or AMX-BF16). Without them torch
    emulates bf16 autocast, several times slower than fp32 (benchmarks/bench_train.py), so
    ``precision: auto`` trains in fp32 there. Where the flags cannot be read: no."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return False
    flags = next((ln.split(":", 1)[1].split() for ln in text.splitlines()
                  if ln.startswith("flags")), [])
    return "avx512_bf16" in flags or "amx_bf16" in flags


def resolve_precision(name: str, device: torch.device) -> torch.dtype | None:
    if name == "auto":
        if device.type == "cpu":
            return torch.bfloat16 if cpu_has_bf16() else None
        return torch.float16
    table = {"bf16": torch.bfloat16, "fp16": torch.float16, "fp32": None}
    if name not in table:
        raise ConfigError(f"trainer.precision: expected auto, bf16, fp16 or fp32, got {name!r}")
    if name == "fp16" and device.type == "cpu":
        raise ConfigError("trainer.precision=fp16 needs CUDA; use bf16 on the CPU")
    return table[name]


def to_device(batch: dict[str, Any], device: torch.device, channels_last: bool
              ) -> dict[str, Any]:
    """A batch's tensors on ``device``, the image channels-last on request."""
    out = {}
    for k, v in batch.items():
        if torch.is_tensor(v):
            v = v.to(device, non_blocking=True)
            if k == "image" and channels_last:
                v = v.contiguous(memory_format=torch.channels_last)
        out[k] = v
    return out
