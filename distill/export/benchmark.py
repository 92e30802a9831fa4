"""``distill export ... benchmark=true``: every artifact on every backend here.

Per row: latency per frame at batch 1 (median and p90 over ``bench.runs`` after
``bench.warmup``), FPS, file size, peak resident memory, the parity result and the accuracy
on an evaluation split through :mod:`distill.eval.evaluate` (so the cost of FP16 and INT8 is
visible next to their speed). Each backend is timed in its own process, so its peak
resident memory is its own (VmHWM: the model, the runtime and one frame).

Also a module: ``python -m distill.export.benchmark <backend> <path> <H> <W> <warmup>
<runs>`` prints one JSON line (what the bundle benchmark runs per backend).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from distill.core.errors import InputError

BACKENDS = ("pytorch", "onnxruntime", "tensorrt")


def _time(fn, x: np.ndarray, warmup: int, runs: int) -> list[float]:
    for _ in range(warmup):
        fn(x)
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn(x)
        out.append(time.perf_counter() - t0)
    return out


def measure(backend: str, path: str, h: int, w: int, warmup: int, runs: int
            ) -> dict[str, Any]:
    """Latencies (s) of one backend on one artifact, in this process."""
    x = np.random.default_rng(0).standard_normal((1, 3, h, w)).astype(np.float32)
    if backend == "pytorch":
        import torch

        from distill.eval.predictors import CheckpointPredictor

        torch.set_grad_enabled(False)
        model = CheckpointPredictor(path).student.eval()
        xt = torch.from_numpy(x)
        times = _time(lambda _: model(xt), x, warmup, runs)
    elif backend == "onnxruntime":
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        times = _time(lambda a: sess.run(None, {"image": a}), x, warmup, runs)
    elif backend == "tensorrt":
        from distill.runtime.tensorrt_runner import EngineRunner

        runner = EngineRunner(path)
        times = _time(lambda a: runner.run(["depth"], {"image": a}), x, warmup, runs)
    else:
        raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return {"times_s": times, "peak_rss_mb": peak_rss_mb()}


def peak_rss_mb() -> float:
    """This process's peak resident memory. VmHWM starts afresh at exec; ``ru_maxrss``
    would carry over the parent's peak through fork + exec on Linux."""
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def measure_in_subprocess(backend: str, path: str, h: int, w: int, warmup: int, runs: int
                          ) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "distill.export.benchmark", backend, path, str(h), str(w),
           str(warmup), str(runs)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    if res.returncode != 0:
        raise RuntimeError(f"benchmark of {path} on {backend} failed: {res.stderr[-800:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _accuracy(kind: str, path: str, stores: list[str], split: str, frames: int
              ) -> dict[str, Any] | None:
    from distill.eval.evaluate import EvalConfig, eval_dataset, evaluate
    from distill.eval.predictors import CheckpointPredictor, OnnxPredictor

    if kind == "tensorrt":
        return None  # measured by parity; evaluating needs the engine runner in eval
    pred = CheckpointPredictor(path) if kind == "pytorch" else OnnxPredictor(path)
    mix = [{"path": s} for s in stores]
    ds, _ = eval_dataset({"path": stores[0] if len(stores) == 1 else None,
                          "mix": [] if len(stores) == 1 else mix}, split, pred.input_size)
    r = evaluate(pred, ds, EvalConfig(max_frames=frames, worst_k=0), progress=False)
    return {"rmse": r["depth"]["rmse"], "abs_rel": r["depth"]["abs_rel"],
            "delta1": r["depth"]["delta1"], "miou": (r["seg"] or {}).get("miou"),
            "near_rmse": next(iter(r["bands"].values()))["rmse"] if r["bands"] else None,
            "frames": r["frames"]}


def benchmark_bundle(out: Path, manifest: dict[str, Any], cfg: Any) -> dict[str, Any]:
    h, w = manifest["input"]["size"]
    bench = cfg.bench
    rows = [("pytorch eager fp32", "pytorch", manifest["source"]["checkpoint"], None)]
    for fname, art in manifest["artifacts"].items():
        if fname.endswith(".onnx"):
            rows.append((f"onnxruntime {art['precision']}", "onnxruntime", str(out / fname),
                         fname))
        elif art.get("status") == "built":
            rows.append(("tensorrt fp16", "tensorrt", str(out / fname), fname))
    stores = [str(bench.eval_data)] if bench.get("eval_data") else \
        manifest["parity_frames"]["stores"]
    table = []
    for label, backend, path, fname in rows:
        m = measure_in_subprocess(backend, path, h, w, int(bench.warmup), int(bench.runs))
        t = np.asarray(m["times_s"]) * 1000
        art = manifest["artifacts"].get(fname, {}) if fname else {}
        size = art.get("size_mb") if fname else round(Path(path).stat().st_size / 1e6, 3)
        acc = _accuracy(backend, path, stores, str(bench.eval_split), int(bench.eval_frames))
        table.append({"row": label, "backend": backend, "artifact": fname or "checkpoint",
                      "latency_ms_median": float(np.median(t)),
                      "latency_ms_p90": float(np.percentile(t, 90)),
                      "fps": float(1000 / np.median(t)), "size_mb": size,
                      "peak_rss_mb": round(m["peak_rss_mb"], 1),
                      "parity_passed": (art.get("parity") or {}).get("passed"),
                      "accuracy": acc})
    base = table[0]["latency_ms_median"]
    print(f"\n{'backend':<22}{'ms med':>8}{'ms p90':>8}{'FPS':>7}{'x eager':>8}{'MB':>8}"
          f"{'RSS MB':>8}{'parity':>8}{'RMSE':>8}{'AbsRel':>8}{'mIoU':>7}")
    for r in table:
        a = r["accuracy"] or {}
        print(f"{r['row']:<22}{r['latency_ms_median']:>8.1f}{r['latency_ms_p90']:>8.1f}"
              f"{r['fps']:>7.1f}{r['latency_ms_median'] / base:>8.2f}{r['size_mb']:>8.1f}"
              f"{r['peak_rss_mb']:>8.0f}{_yes(r['parity_passed']):>8}{_n(a.get('rmse')):>8}"
              f"{_n(a.get('abs_rel')):>8}{_n(a.get('miou')):>7}")
    return {"batch": 1, "size": [h, w], "runs": int(bench.runs), "rows": table,
            "eval": {"stores": stores, "split": str(bench.eval_split)}}


def _yes(v: Any) -> str:
    return "-" if v is None else ("yes" if v else "NO")


def _n(v: Any) -> str:
    return "-" if v is None else f"{v:.3f}"


if __name__ == "__main__":
    b, p, hh, ww, wu, rn = sys.argv[1:7]
    print(json.dumps(measure(b, p, int(hh), int(ww), int(wu), int(rn))))
