"""FP16 ONNX: FP16 weights and compute, FP32 inputs and outputs, and the EfficientViT
linear attention kept in FP32.

The attention's ``q @ (k^T v)`` sums over every pixel and is divided by a sum of the same
size; in FP16 those sums overflow or lose the divisor's precision, which is the known source
of NaN and garbage depth in TensorRT FP16 builds (REFERENCE.md). timm computes it in FP32
in PyTorch too. Here every non-convolution node of a LiteMLA block (ONNX scope
``.../context_module/main/...``) stays FP32; its convolutions (qkv, multi-scale
aggregation, projection) run in FP16. Casts are inserted at the boundaries by
``onnxconverter-common``; the FP32 -> FP16 -> FP32 round trips it leaves between two FP32
nodes are removed (the attention's numerator exceeds FP16's range in a trained student).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import onnx

ATTENTION_SCOPE = "/context_module/main/"


def attention_nodes(model: onnx.ModelProto) -> list[str]:
    """Names of the nodes kept in FP32: the linear attention of every LiteMLA block."""
    return [n.name for n in model.graph.node
            if ATTENTION_SCOPE in n.name and n.op_type != "Conv"]


def _float_outputs(model: onnx.ModelProto) -> None:
    """Make every graph output FP32. onnxconverter-common ends a graph whose last node is
    FP32 (here the final Resize, on its default block list) with a Cast *to* FP16 even with
    ``keep_io_types``; such a Cast is turned into a Cast to FP32."""
    producer = {out: n for n in model.graph.node for out in n.output}
    for out in model.graph.output:
        tt = out.type.tensor_type
        if tt.elem_type != onnx.TensorProto.FLOAT16:
            continue
        node = producer.get(out.name)
        if node is None or node.op_type != "Cast":
            raise ValueError(f"FP16 graph output {out.name!r} is not produced by a Cast; "
                             f"cannot make it FP32")
        for attr in node.attribute:
            if attr.name == "to":
                attr.i = onnx.TensorProto.FLOAT
        tt.elem_type = onnx.TensorProto.FLOAT


def _drop_round_trips(model: onnx.ModelProto) -> int:
    """Remove FP32 -> FP16 -> FP32 cast pairs; returns how many consumers were rewired.

    onnxconverter-common casts the output of a node kept in FP32 to FP16 and, for a consumer
    that is kept in FP32 too, back to FP32. The round trip loses range: the linear
    attention's numerator reaches 6-7e4 in a trained student, past FP16's 65,504, and comes
    back as inf (NaN depth). Consumers of such a pair read the FP32 tensor directly."""
    nodes = list(model.graph.node)
    to = {n.name: next((a.i for a in n.attribute if a.name == "to"), None)
          for n in nodes if n.op_type == "Cast"}
    producer = {o: n for n in nodes for o in n.output}
    graph_out = {o.name for o in model.graph.output}
    rename: dict[str, str] = {}
    for n in nodes:
        if n.op_type != "Cast" or to[n.name] != onnx.TensorProto.FLOAT:
            continue
        first = producer.get(n.input[0])
        if first is None or first.op_type != "Cast" or to[first.name] != onnx.TensorProto.FLOAT16:
            continue
        if n.output[0] not in graph_out:
            rename[n.output[0]] = first.input[0]   # the FP32 tensor before the round trip
    for n in nodes:
        for i, name in enumerate(n.input):
            if name in rename:
                n.input[i] = rename[name]
    used = {i for n in model.graph.node for i in n.input} | graph_out
    dead = [n for n in model.graph.node if n.op_type == "Cast" and n.output[0] not in used]
    while dead:   # the now unused second casts, then first casts nobody reads any more
        for n in dead:
            model.graph.node.remove(n)
        used = {i for n in model.graph.node for i in n.input} | graph_out
        dead = [n for n in model.graph.node if n.op_type == "Cast" and n.output[0] not in used]
    return len(rename)


def to_fp16(src: str | Path, dst: str | Path, keep_fp32: list[str] | None = None
            ) -> tuple[Path, list[str], int]:
    """Convert ``src`` to ``dst``; returns (dst, the names of the nodes kept in FP32, the
    number of weights too small for FP16 that were flushed to +-1e-7)."""
    from onnxconverter_common import float16

    model = onnx.load(str(src))
    keep = attention_nodes(model) if keep_fp32 is None else list(keep_fp32)
    with warnings.catch_warnings(record=True) as caught:  # one per tiny weight: counted
        warnings.simplefilter("always")
        fp16 = float16.convert_float_to_float16(model, keep_io_types=True,
                                                node_block_list=keep, disable_shape_infer=False)
    truncated = sum("truncated" in str(w.message) for w in caught)
    _float_outputs(fp16)
    _drop_round_trips(fp16)
    # the converter's own shape annotations give the two Resize outputs one symbolic shape
    # (1 vs 6 channels), which misleads ONNX Runtime's buffer reuse: infer them afresh
    del fp16.graph.value_info[:]
    fp16 = onnx.shape_inference.infer_shapes(fp16)
    dst = Path(dst)
    onnx.save(fp16, str(dst))
    onnx.checker.check_model(str(dst))
    return dst, keep, truncated
