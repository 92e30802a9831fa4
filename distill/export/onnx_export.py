"""The FP32 ONNX graph of a student: input ``image`` (B, 3, H, W) float32, ImageNet-
normalised; outputs ``depth`` (B, 1, H, W) metres and ``seg_logits`` (B, 6, H, W), and
``log_b`` (B, 1, H, W) for a student with an uncertainty head (``model.uncertainty``).

The batch is dynamic; height and width are fixed to the training size unless
``dynamic_hw`` (the decoders resize each stage to its skip connection, so any size works).
Exported with the TorchScript-based exporter, whose node names keep the module path (the
FP16 and TensorRT steps find the attention layers by it).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import onnx
import torch

from distill.config import ConfigError

INPUT = "image"
OUTPUTS = ("depth", "seg_logits")
UNCERTAINTY = "log_b"


def output_names(student: torch.nn.Module) -> tuple[str, ...]:
    """The graph's outputs for this student (its uncertainty head adds ``log_b``)."""
    cfg = getattr(student, "cfg", None)
    return (*OUTPUTS, UNCERTAINTY) if getattr(cfg, "uncertainty", False) else OUTPUTS


def export_onnx(student: torch.nn.Module, size: tuple[int, int], path: str | Path,
                opset: int = 17, dynamic_hw: bool = False) -> Path:
    """Write and check ``path``; returns it."""
    h, w = int(size[0]), int(size[1])
    if h < 32 or w < 32:
        raise ConfigError(f"export size {h}x{w}: height and width must be at least 32")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = student.eval().to(memory_format=torch.contiguous_format).float().cpu()
    axes = {0: "batch"} if not dynamic_hw else {0: "batch", 2: "height", 3: "width"}
    outputs = output_names(student)
    dynamic = {INPUT: axes, **{o: dict(axes) for o in outputs}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation and tracer notices
        torch.onnx.export(model, (torch.zeros(1, 3, h, w),), str(path), input_names=[INPUT],
                          output_names=list(outputs), dynamic_axes=dynamic,
                          opset_version=opset, do_constant_folding=True, dynamo=False)
    onnx.checker.check_model(str(path), full_check=True)
    return path
