"""Static INT8 ONNX (QDQ by default) calibrated on frames of a frame store.

What gets quantized is configurable because it decides whether INT8 pays at all: the
EfficientViT student is dominated by depthwise convolutions, the linear attention and
element-wise ops, where INT8 kernels gain little and the quantize/dequantize pairs cost
time. :class:`Int8Config` chooses the op types, whether depthwise (grouped) convolutions and
the attention blocks are left in FP32, per-channel weights, symmetric activations, the
calibration method and the format (QDQ, the input TensorRT expects, or QOperator).
``benchmarks/bench_export.py`` measures the configurations against ONNX Runtime FP32.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx

from distill.config import ConfigError
from distill.export.fp16 import ATTENTION_SCOPE


@dataclass
class Int8Config:
    """``export.int8`` in ``conf/export.yaml``."""

    op_types: list[str] = field(default_factory=lambda: ["Conv"])   # [] = every op ORT can
    scopes: list[str] = field(default_factory=list)  # only nodes whose name contains one
    exclude_depthwise: bool = True     # grouped convolutions stay FP32
    exclude_attention: bool = True     # LiteMLA blocks (their convolutions too) stay FP32
    per_channel: bool = True
    symmetric_activations: bool = False
    reduce_range: bool = False
    format: str = "qdq"                # qdq | qoperator
    method: str = "minmax"             # minmax | entropy | percentile
    calibration_frames: int = 32

    def __post_init__(self) -> None:
        if self.format not in ("qdq", "qoperator"):
            raise ConfigError(f"export.int8.format: qdq or qoperator, got {self.format!r}")
        if self.method not in ("minmax", "entropy", "percentile"):
            raise ConfigError(f"export.int8.method: minmax, entropy or percentile, got "
                              f"{self.method!r}")
        if self.calibration_frames < 1:
            raise ConfigError("export.int8.calibration_frames must be >= 1")
        self.op_types = [str(o) for o in self.op_types]
        self.scopes = [str(o) for o in self.scopes]


def excluded_nodes(model: onnx.ModelProto, cfg: Int8Config) -> list[str]:
    out = []
    for n in model.graph.node:
        if cfg.exclude_attention and ATTENTION_SCOPE in n.name:
            out.append(n.name)
        elif cfg.exclude_depthwise and n.op_type == "Conv":
            group = next((a.i for a in n.attribute if a.name == "group"), 1)
            if group > 1:
                out.append(n.name)
    return out


class _Reader:
    """onnxruntime's CalibrationDataReader over a list of (1, 3, H, W) arrays."""

    def __init__(self, name: str, batches: Iterable[np.ndarray]):
        self.name = name
        self.it = iter(batches)

    def get_next(self):
        x = next(self.it, None)
        return None if x is None else {self.name: x}

    def rewind(self) -> None:  # onnxruntime >= 1.16 may call it
        pass


def to_int8(src: str | Path, dst: str | Path, calibration: list[np.ndarray],
            cfg: Int8Config | None = None) -> tuple[Path, dict]:
    """Quantize ``src`` to ``dst`` with ``calibration`` images ((1, 3, H, W) float32,
    normalised as the model expects); returns (dst, a summary of what was quantized)."""
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    cfg = cfg or Int8Config()
    if not calibration:
        raise ConfigError("INT8 export needs calibration frames (export.calibration_store)")
    src, dst = Path(src), Path(dst)
    prepped = dst.with_suffix(".prep.onnx")
    quant_pre_process(str(src), str(prepped), skip_symbolic_shape=True)
    model = onnx.load(str(prepped))
    exclude = excluded_nodes(model, cfg)
    method = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
              "percentile": CalibrationMethod.Percentile}[cfg.method]
    name = model.graph.input[0].name
    only = None
    if cfg.scopes:
        only = [n.name for n in model.graph.node if any(sc in n.name for sc in cfg.scopes)
                and (not cfg.op_types or n.op_type in cfg.op_types)]
    try:
        quantize_static(
            str(prepped), str(dst), _Reader(name, calibration),
            quant_format=QuantFormat.QDQ if cfg.format == "qdq" else QuantFormat.QOperator,
            op_types_to_quantize=cfg.op_types or None, per_channel=cfg.per_channel,
            reduce_range=cfg.reduce_range, activation_type=QuantType.QInt8 if
            cfg.symmetric_activations else QuantType.QUInt8, weight_type=QuantType.QInt8,
            nodes_to_exclude=exclude, nodes_to_quantize=only, calibrate_method=method,
            extra_options={"ActivationSymmetric": cfg.symmetric_activations})
    finally:
        prepped.unlink(missing_ok=True)
        for extra in dst.parent.glob(dst.stem + ".prep*"):
            extra.unlink(missing_ok=True)
    q = onnx.load(str(dst))
    n_q = sum(1 for n in q.graph.node if n.op_type in ("QuantizeLinear", "QLinearConv",
                                                        "ConvInteger", "QLinearMatMul"))
    targets = [n for n in model.graph.node if not cfg.op_types or n.op_type in cfg.op_types]
    return dst, {"quantizable_nodes": len(targets),
                 "excluded": len([n for n in targets if n.name in set(exclude)]),
                 "quantize_nodes": n_q, "calibration_frames": len(calibration)}
