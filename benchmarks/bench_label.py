"""Labelling throughput across processes: frames/s of ``distill label`` with one process and
with two under ``torchrun``, in one run, on copies of one store with one ONNX teacher (the
Depth-Anything-V2-Small-sized stand-in of ``standins.py``: a ViT-S/14 at 504 x 504).

Settings, each on a fresh copy of the store (so each labels every frame):

- one process, ONNX Runtime on all cores (the baseline);
- one process, one thread;
- two processes under ``torchrun``, one thread each (the two ranks share the machine's
  cores, so each gets one).

The rate is the one ``distill label`` prints (frames over the labelling time, without the
process start-up), and each setting's ratio is to the baseline. The labels of every setting
are compared byte for byte with the baseline's. The table ends with a projection for a
50,000-frame store: the measured per-frame cost divided over N workers, marked as one.

Usage: python benchmarks/bench_label.py [--frames 24] [--out runs/bench_label]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

PROJECTED_FRAMES = 50_000


def write_store(root: Path, frames: int, hw: tuple[int, int]) -> Path:
    """A one-sequence store of ``frames`` random RGB frames."""
    from distill.data.framestore import Camera, FrameStoreWriter, StoreMeta

    h, w = hw
    meta = StoreMeta(name="bench_label", camera=Camera(w, h, 0.8 * w, 0.8 * w, w / 2, h / 2),
                     modalities=("rgb",), sequences=["seq"])
    rng = np.random.default_rng(0)
    with FrameStoreWriter(root, meta) as wr:
        for i in range(frames):
            wr.write("seq", i, i * 33_000_000, None,
                     rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    return root


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_label(store: Path, model: Path, processes: int, threads: int | None) -> dict[str, Any]:
    """One ``distill label`` over ``store``; its printed time and rate."""
    args = ["label", "teacher=onnx", f"teacher.path={model}", "teacher.input.short_side=null",
            "teacher.input.multiple_of=1", f"teacher.threads={threads or 'null'}",
            f"store={store}", "batch_size=1", "progress=false"]
    launch = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node",
              str(processes), "--master_addr", "127.0.0.1", "--master_port",
              str(_free_port())] if processes > 1 else [sys.executable]
    r = subprocess.run([*launch, "-m", "distill", *args], capture_output=True, text=True,
                       env={**os.environ, "OMP_NUM_THREADS": str(threads or os.cpu_count())})
    if r.returncode != 0:
        raise SystemExit(f"distill label failed:\n{r.stderr[-3000:]}")
    m = re.search(r"(\d+) frames labelled.* in ([\d.]+) s; ([\d.]+) frames/s", r.stdout)
    if not m:
        raise SystemExit(f"no rate in distill label's summary:\n{r.stdout}")
    return {"labelled": int(m.group(1)), "seconds": float(m.group(2)),
            "frames_per_s": float(m.group(3))}


def labels(store: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((store / "seq" / "teacher").glob("*.npy"))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--size", type=int, nargs=2, default=[240, 320], metavar=("H", "W"))
    ap.add_argument("--standins", type=Path, default=Path("runs/standins"))
    ap.add_argument("--out", type=Path, default=Path("runs/bench_label"))
    args = ap.parse_args(argv)
    import standins
    from results import save

    model = standins.build(args.standins)["depth"].parent / "depth.onnx"
    work = args.out / "stores"
    shutil.rmtree(work, ignore_errors=True)
    base = write_store(work / "base", args.frames, tuple(args.size))
    cores = os.cpu_count() or 1
    settings = [("one process, all cores", 1, None), ("one process, one thread", 1, 1),
                ("two processes (torchrun), one thread each", 2, 1)]
    rows, first = [], None
    for name, procs, threads in settings:
        store = work / f"p{procs}_t{threads or cores}"
        shutil.copytree(base, store)
        r = run_label(store, model, procs, threads)
        same = first is None or labels(store) == first
        first = first if first is not None else labels(store)
        rows.append({"setting": name, "processes": procs, "threads": threads or cores, **r,
                     "labels_identical_to_baseline": same})
        print(f"{name}: {r['frames_per_s']:.2f} frames/s", file=sys.stderr)
    baseline = rows[0]["frames_per_s"]
    for r in rows:
        r["ratio"] = r["frames_per_s"] / baseline
    per_frame = 1.0 / baseline
    text = [f"`distill label`, ONNX stand-in teacher (ViT-S/14, 504 x 504), {args.frames} "
            f"frames at {args.size[0]} x {args.size[1]}, batch 1, {cores} cores; one run",
            "", "| setting | processes x threads | frames/s | ratio to one process | "
            "labels identical |", "| --- | --- | --- | --- | --- |"]
    text += [f"| {r['setting']} | {r['processes']} x {r['threads']} | "
             f"{r['frames_per_s']:.2f} | {r['ratio']:.2f}x | "
             f"{'yes' if r['labels_identical_to_baseline'] else 'no'} |" for r in rows]
    text += ["", f"**Projection** (not a measurement): {PROJECTED_FRAMES:,} frames at the "
             f"measured {per_frame:.2f} s per frame take "
             + ", ".join(f"{PROJECTED_FRAMES * per_frame / n / 3600:.1f} h on {n}"
                         for n in (1, 2, 4, 8))
             + " workers of this speed, if they scale linearly."]
    save(args.out, "bench_label", {"frames": args.frames, "size": args.size, "cores": cores,
                                   "rows": rows, "seconds_per_frame": per_frame},
         "\n".join(text))
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
