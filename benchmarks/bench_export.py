"""Inference speed of the exported student at 240x320, batch 1, measured in one run.

1. PyTorch eager FP32 (the baseline) against ONNX Runtime FP32 and FP16 on the CPU.
2. Every latency as a multiple of the compute floor: the model's FLOPs (counted with
   torch.utils.flop_counter) divided by a measured FP32 matrix-multiply rate of this machine.
3. INT8 configurations (which ops and layers are quantized, QDQ vs QOperator, per-channel,
   symmetric activations): latency against ONNX Runtime FP32 and the accuracy cost against
   the FP32 model on real frames (depth max abs / RMSE in metres, segmentation agreement).

Usage: python benchmarks/bench_export.py [--checkpoint ckpt.pt] [--runs 30]
Without --checkpoint the weights are random: latencies are the same, accuracy costs are not
meaningful (a trained checkpoint gives them).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from distill.config import compose
from distill.data.dataset import FrameDataset
from distill.data.synthetic.generate import generate, job_from_config
from distill.export.fp16 import to_fp16
from distill.export.int8 import Int8Config, to_int8
from distill.export.onnx_export import export_onnx
from distill.export.parity import ParityThresholds, compare, reference_outputs, run_artifact
from distill.models import StudentConfig, build_student

H, W = 240, 320
CONFIGS = {  # name -> Int8Config fields
    "all Conv, QDQ, per-channel": dict(exclude_depthwise=False, exclude_attention=False),
    "Conv w/o depthwise": dict(),
    "Conv w/o depthwise, attention kept FP32": dict(exclude_attention=True),
    "Conv w/o depthwise, attention quantized": dict(exclude_attention=False),
    "Conv w/o depthwise, symmetric activations": dict(symmetric_activations=True),
    "Conv w/o depthwise, per-tensor": dict(per_channel=False),
    "Conv w/o depthwise, QOperator": dict(format="qoperator"),
    "Conv + MatMul w/o depthwise": dict(op_types=["Conv", "MatMul"], exclude_attention=False),
    "every op ORT quantizes, w/o depthwise": dict(op_types=[], exclude_attention=False),
    "every op ORT quantizes, depthwise too": dict(op_types=[], exclude_depthwise=False,
                                                  exclude_attention=False),
    "every op, depthwise too, QOperator": dict(op_types=[], exclude_depthwise=False,
                                               exclude_attention=False, format="qoperator"),
    "Conv w/o depthwise, entropy calibration": dict(method="entropy"),
    "Conv w/o depthwise, percentile calibration": dict(method="percentile"),
    "decoders + heads, Conv/ConvTranspose": dict(op_types=["Conv", "ConvTranspose"],
                                                 scopes=["decoder", "head"]),
    "decoders + heads, every op": dict(op_types=[], scopes=["decoder", "head"]),
    "decoders + heads + stage 3, every op": dict(op_types=[], exclude_attention=False,
                                                 scopes=["decoder", "head", "stages_3"]),
    "decoders + heads, every op, percentile": dict(op_types=[], scopes=["decoder", "head"],
                                                   method="percentile"),
    "decoders, every op (heads FP32)": dict(op_types=[], scopes=["decoder"]),
    "decoders, Conv/ConvTranspose (heads FP32)": dict(op_types=["Conv", "ConvTranspose"],
                                                      scopes=["decoder"]),
}


def matmul_rate(n: int = 1536, reps: int = 10) -> float:
    """Measured FP32 GEMM FLOP/s with torch's BLAS and its threads (best of reps)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    best = min(_timed(lambda: torch.mm(a, b)) for _ in range(reps))
    return 2 * n ** 3 / best


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def model_flops(model: torch.nn.Module) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        model(torch.zeros(1, 3, H, W))
    return float(fc.get_total_flops())


def latency(fn, x, warmup: int, runs: int) -> float:
    for _ in range(warmup):
        fn(x)
    return float(np.median([_timed(lambda: fn(x)) for _ in range(runs)]))


def paired(a, b, x, warmup: int, runs: int, rounds: int = 3) -> tuple[float, float]:
    """Median latencies of sessions a and b measured in alternating rounds, so that a
    change in machine load hits both (the ratio is what is reported)."""
    ta, tb = [], []
    for _ in range(rounds):
        ta.append(latency(lambda v: a.run(None, {"image": v}), x, warmup, runs))
        tb.append(latency(lambda v: b.run(None, {"image": v}), x, warmup, runs))
    return float(np.median(ta)), float(np.median(tb))


def session(path: Path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--frames", type=int, default=16, help="calibration and parity frames")
    args = ap.parse_args()
    torch.set_grad_enabled(False)
    if args.checkpoint:
        from distill.eval.predictors import CheckpointPredictor

        student = CheckpointPredictor(args.checkpoint).student.eval()
    else:
        torch.manual_seed(0)
        student = build_student(StudentConfig()).eval()
    print(f"{student.cfg.backbone}, batch 1, {H}x{W}, {torch.get_num_threads()} threads, "
          f"{'trained' if args.checkpoint else 'random'} weights")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        store = tmp / "corridor"
        generate(job_from_config(compose("synth", [
            f"out={store}", f"frames={2 * args.frames}", "val_fraction=0",
            f"sequence_length={2 * args.frames}"])), progress=False)
        ds = FrameDataset(store, size=(H, W))
        images = np.stack([ds[i]["image"].numpy() for i in range(len(ds))]).astype(np.float32)
        cal, par = images[::2], images[1::2]
        fp32 = export_onnx(student, (H, W), tmp / "model.onnx")
        fp16, _, _ = to_fp16(fp32, tmp / "model.fp16.onnx")
        x = par[:1]
        xt = torch.from_numpy(x)
        rate = matmul_rate()
        flops = model_flops(student)
        floor = flops / rate
        rows = [("pytorch eager fp32", latency(lambda _: student(xt), x, args.warmup,
                                               args.runs))]
        sessions = {"onnxruntime fp32": session(fp32), "onnxruntime fp16": session(fp16)}
        for name, s in sessions.items():
            rows.append((name, latency(lambda a, s=s: s.run(None, {"image": a}), x,
                                       args.warmup, args.runs)))
        print(f"model {flops / 1e9:.2f} GFLOP per frame; measured FP32 matmul "
              f"{rate / 1e9:.1f} GFLOP/s; compute floor {floor * 1e3:.1f} ms")
        base = rows[0][1]
        print(f"{'backend':<44}{'ms':>8}{'x eager':>9}{'x floor':>9}")
        for name, t in rows:
            print(f"  {name:<42}{t * 1e3:>8.1f}{t / base:>9.2f}{t / floor:>9.1f}")
        print(f"ONNX Runtime FP32 / PyTorch eager FP32 = {rows[1][1] / base:.2f} "
              f"(issue target <= 0.8)")
        ref = reference_outputs(student, par)
        loose = ParityThresholds(1e9, 1e9, 0.0)
        print(f"\nINT8 configurations ({len(cal)} calibration frames, parity on {len(par)}; "
              f"x ort32: against ONNX Runtime FP32 timed in alternating rounds):")
        print(f"{'configuration':<44}{'ms':>8}{'x ort32':>9}{'x floor':>9}{'max|d| m':>10}"
              f"{'rmse m':>9}{'seg agr':>9}")
        for name, kw in CONFIGS.items():
            out = tmp / f"int8_{abs(hash(name))}.onnx"
            to_int8(fp32, out, [c[None] for c in cal], Int8Config(**kw))
            s = session(out)
            t, t32 = paired(s, sessions["onnxruntime fp32"], x, args.warmup, args.runs)
            p = compare(ref, run_artifact(s, par), loose)
            print(f"  {name:<42}{t * 1e3:>8.1f}{t / t32:>9.2f}{t / floor:>9.1f}"
                  f"{p['depth_max_abs_m']:>10.3f}{p['depth_rmse_m']:>9.3f}"
                  f"{p['seg_agreement']:>9.3f}")


if __name__ == "__main__":
    main()
