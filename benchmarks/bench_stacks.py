"""The paper's perception-stack table (P1-P4), measured here on the CPU.

Each stack runs in its own process (so its peak RSS is its own) over the same live
synthetic frames (lobby, with pedestrians), through the fusion runtime with ONNX Runtime
models: P1 and P2-P3's depth model, P2-P3's detector every frame, P3's segmenter when the
event trigger fires (distill/runtime/trigger.py, its defaults), and P4's student bundle.
P1 replays L+D (it has no labels), P2-P4 replay A5 (class-aware inflation).

Models: ``--depth`` (a foreign relative-depth model YAML), ``--detector`` and
``--segmenter`` (their YAMLs) run as given: their own boxes drive the trigger. Without them
the benchmark builds stand-ins of the paper's models with random weights
(benchmarks/standins.py: ViT-S/14 at 504 for DA3-Small, a YOLOv8n-sized detector at 640,
an EfficientViT-SAM-sized segmenter at 512): they give the cost, while the simulated
detector and segmenter (the world's truth with distill/data/synthetic/detector.py's error
model) give the boxes and masks, since random weights detect nothing. ``--student``: P4's
export bundle.

Per stack: depth-model, detector and segmenter latency (ms; the segmenter's when it fires
and per frame on average), the trigger rate, the runtime's own ms, the total per frame,
FPS, and the peak RSS of the process and over the rendered source; every network runs
``--warmup`` times on the first image before the timed frames, which all count (the
trigger too, from the first frame). Also P3's mean cost against P2's (the target: within
10 %). Writes ``<out>/stacks.json`` and ``<out>/stacks.md`` (printed).

Usage: python benchmarks/bench_stacks.py [--frames 90] [--seeds 71 72 73]
    [--student export/site_u]
    [--depth da3.yaml] [--detector yolov8n.yaml] [--segmenter sam.yaml] [--threads 2]
    [--standins runs/standins] [--out runs/bench_stacks]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

STACKS = ("P1", "P2", "P3", "P4")
PAPER = {"P1": "21.9 FPS, 5.1 GB", "P2": "19.2 FPS, 5.7 GB", "P3": "21.8 FPS, 6.5 GB",
         "P4": "218 FPS, 2.7 GB"}   # Jetson Orin Nano, the paper's table


def _rss_mb() -> float:
    """This process's resident set size now (MB)."""
    import os

    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


class CostedDetector:
    """A stand-in detector network run for its cost; the simulated detector's boxes."""

    def __init__(self, sim: Any, net: Any):
        self.sim, self.net, self.ms = sim, net, []

    def feed(self, view: Any, index: int) -> None:
        self.sim.feed(view, index)

    def detect(self, rgb):
        t0 = time.perf_counter()
        self.net.detect(rgb)
        self.ms.append(1e3 * (time.perf_counter() - t0))
        return self.sim.detect(rgb)


class CostedSegmenter:
    """A stand-in segmenter run on the real prompts for its cost; the simulated masks."""

    def __init__(self, sim: Any, net: Any):
        self.sim, self.net, self.ms = sim, net, []

    def masks(self, rgb, boxes):
        t0 = time.perf_counter()
        self.net.masks(rgb, boxes)
        self.ms.append(1e3 * (time.perf_counter() - t0))
        return self.sim.masks(rgb, boxes)


def one(args: argparse.Namespace) -> dict[str, Any]:
    """One stack in this process: its per-frame costs over the frames."""
    import numpy as np

    from distill.data.synthetic.detector import SimDetectorConfig, SimulatedDetector
    from distill.eval.replay import SyntheticSource, with_semantics
    from distill.eval.stacks import peak_rss_mb
    from distill.runtime.backend import OnnxBackend
    from distill.runtime.detector import OnnxDetector
    from distill.runtime.pipeline import FusionPipeline, PipelineConfig, named_config
    from distill.runtime.segmenter import OnnxSegmenter
    from distill.runtime.semantics import Semantics
    from distill.runtime.trigger import EventTrigger

    name = args.one
    seed = args.seeds[0]
    src = SyntheticSource(args.scene, args.frames, seed)
    frames = iter(src.frames())
    first = next(frames)      # the world and its first render exist before any model
    rss_source = _rss_mb()
    t = args.threads
    backend = OnnxBackend(args.student if name == "P4" else args.depth, threads=t)
    sem = None
    if name in ("P2", "P3"):
        sim = SimulatedDetector(SimDetectorConfig(), seed)
        det = OnnxDetector(args.detector, threads=t)
        seg = OnnxSegmenter(args.segmenter, threads=t) if name == "P3" else None
        if args.standin:
            det = CostedDetector(sim, det)
            seg = CostedSegmenter(sim, seg) if seg is not None else None
        sem = Semantics(det, seg, EventTrigger() if seg is not None else None,
                        args.refine_boxes)
    rgb = first[0].rgb   # each network warmed up outside the timed frames
    box = np.array([[0, 0, rgb.shape[1] // 2, rgb.shape[0] // 2]], np.float32)
    for _ in range(args.warmup):
        backend.infer(rgb)
        if sem is not None:
            getattr(sem.detector, "net", sem.detector).detect(rgb)
            if sem.segmenter is not None:
                getattr(sem.segmenter, "net", sem.segmenter).masks(rgb, box)
    config = "L+D" if name == "P1" else "A5"
    base = PipelineConfig()
    pipe = FusionPipeline(named_config(config, base), backend)
    rows, steps = [], []

    def frames_with_first():
        yield first
        yield from frames

    for frame, _teacher, _moving in frames_with_first():
        n_det = len(getattr(sem.detector, "ms", [])) if sem is not None else 0
        n_seg = len(getattr(sem.segmenter, "ms", []) or []) if sem is not None else 0
        t0 = time.perf_counter()
        if sem is not None:
            frame = with_semantics(frame, sem, src, base, steps)
        r = pipe.step(frame)
        total = 1e3 * (time.perf_counter() - t0)
        if sem is not None and args.standin:   # the simulated models' own time left out
            s = steps[-1]
            det_ms = sem.detector.ms[n_det] if len(sem.detector.ms) > n_det else 0.0
            seg_ms = sem.segmenter.ms[n_seg] if (sem.segmenter is not None and
                                                 len(sem.segmenter.ms) > n_seg) else 0.0
            total -= s.ms["detector"] + s.ms["segmenter"] - det_ms - seg_ms
        elif sem is not None:
            det_ms, seg_ms = steps[-1].ms["detector"], steps[-1].ms["segmenter"]
        else:
            det_ms = seg_ms = 0.0
        depth = r.timings_ms.get("inference", 0.0)
        fired = bool(steps[-1].fired) if sem is not None else False
        rows.append((depth, det_ms, seg_ms, fired, total))
    a = np.asarray(rows, np.float64)
    fired = a[:, 3] > 0
    peak = peak_rss_mb()
    return {"stack": name, "config": config, "seed": seed, "frames": len(rows),
            "ms_depth": float(a[:, 0].mean()),
            "ms_detector": float(a[:, 1].mean()) if sem is not None else None,
            "ms_segmenter_per_frame": float(a[:, 2].mean()) if name == "P3" else None,
            "ms_segmenter_when_fired": float(a[fired, 2].mean())
            if name == "P3" and fired.any() else None,
            "trigger_rate": float(fired.mean()) if name == "P3" else None,
            "boxes_per_event": float(sem.boxes_refined / fired.sum())
            if name == "P3" and fired.any() else None,
            "ms_total": float(a[:, 4].mean()),
            "ms_runtime": float((a[:, 4] - a[:, 0] - a[:, 1] - a[:, 2]).mean()),
            "fps": float(1e3 / a[:, 4].mean()),
            "peak_rss_mb": peak, "rss_over_source_mb": peak - rss_source}


def merge(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One stack over its seeds: the mean of each value (every seed has as many frames),
    with the per-seed trigger rates and totals kept for the spreads."""
    out = dict(runs[0])
    for k, v in runs[0].items():
        if isinstance(v, float):
            vals = [r[k] for r in runs if r[k] is not None]
            out[k] = sum(vals) / len(vals) if vals else None
    out["seed"] = [r["seed"] for r in runs]
    out["per_seed"] = {k: [r[k] for r in runs] for k in ("trigger_rate", "ms_total")}
    return out


def _spread(v: list[float], scale: float = 1.0, fmt: str = ".1f") -> str:
    return f" [{scale * min(v):{fmt}}-{scale * max(v):{fmt}}]" if len(v) > 1 else ""


def _f(v: float | None, fmt: str = ".1f", unit: str = "") -> str:
    return "-" if v is None else f"{v:{fmt}}{unit}"


def table(result: dict[str, Any]) -> str:
    rows = result["stacks"]
    lines = [f"{result['scene']} (seeds {', '.join(map(str, result['seeds']))}; means over "
             f"the seeds, [min-max] where it varies), {result['frames']} timed frames per seed "
             f"({result['warmup']} warm-up runs of each network first), ONNX Runtime on the CPU "
             f"({result['threads'] or 'all'} threads); models: {result['models']}", "",
             "| stack | config | depth ms | detector ms | segmenter ms when fired | "
             "segmenter on | segmenter ms per frame | runtime ms | total ms | FPS | "
             "peak RSS MB | RSS over source MB | paper (Orin Nano) |",
             "|" + "---|" * 13]
    for r in rows:
        lines.append("| " + " | ".join([
            r["stack"], r["config"], _f(r["ms_depth"]), _f(r["ms_detector"]),
            _f(r["ms_segmenter_when_fired"]),
            _f(None if r["trigger_rate"] is None else 100 * r["trigger_rate"], ".1f", " %")
            + (_spread(r["per_seed"]["trigger_rate"], 100)
               if r["trigger_rate"] is not None else ""),
            _f(r["ms_segmenter_per_frame"]), _f(r["ms_runtime"]), _f(r["ms_total"]),
            _f(r["fps"], ".2f"), _f(r["peak_rss_mb"], ".0f"), _f(r["rss_over_source_mb"], ".0f"),
            PAPER[r["stack"]]]) + " |")
    by = {r["stack"]: r for r in rows}
    if "P2" in by and "P3" in by:
        p2, p3 = by["P2"], by["P3"]
        d = 100 * (p3["ms_total"] / p2["ms_total"] - 1)
        per = [100 * (b / a - 1) for a, b in zip(p2["per_seed"]["ms_total"],
                                                  p3["per_seed"]["ms_total"], strict=True)]
        share = 100 * p3["ms_segmenter_per_frame"] / p2["ms_total"]
        lines += ["", f"P3's mean cost per frame against P2's: {d:+.1f} %"
                      f"{_spread(per)} measured (target: within 10 %); the segmenter's "
                      f"{p3['ms_segmenter_per_frame']:.1f} ms per frame on average is "
                      f"{share:.1f} % of P2's, on {100 * p3['trigger_rate']:.1f} % of frames"
                      f"{_spread(p3['per_seed']['trigger_rate'], 100)}, "
                      f"{_f(p3.get('boxes_per_event'))} boxes refined per event "
                      f"(refine_boxes={result['refine_boxes']})"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="lobby")
    ap.add_argument("--seeds", type=int, nargs="+", default=[71, 72, 73])
    ap.add_argument("--frames", type=int, default=90, help="timed frames per stack and seed")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--student", default="export/site_u", help="P4's export bundle")
    ap.add_argument("--depth", help="P1-P3's relative-depth model YAML (default: stand-in)")
    ap.add_argument("--detector", help="P2-P3's detector YAML (default: stand-in)")
    ap.add_argument("--segmenter", help="P3's segmenter YAML (default: stand-in)")
    ap.add_argument("--standins", type=Path, default=Path("runs/standins"),
                    help="where the stand-in models are built and kept")
    ap.add_argument("--threads", type=int, default=None, help="ONNX Runtime threads")
    ap.add_argument("--stacks", nargs="+", default=list(STACKS), choices=STACKS)
    ap.add_argument("--refine-boxes", default="event", choices=("event", "all"),
                    help="which boxes a P3 event refines (run.semantics.refine_boxes)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_stacks"))
    ap.add_argument("--one", choices=STACKS, help=argparse.SUPPRESS)   # a child process
    ap.add_argument("--json", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--standin", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        args.json.write_text(json.dumps(one(args)))
        return 0
    if not Path(args.student).exists() and "P4" in args.stacks:
        ap.error(f"--student {args.student}: no such export bundle")
    given = {k: getattr(args, k) for k in ("depth", "detector", "segmenter")}
    standin = not (given["detector"] and given["segmenter"])
    sys.path.insert(0, str(Path(__file__).parent))
    from results import save

    if not all(given.values()):
        import standins

        print(f"building the stand-in models in {args.standins} (random weights, for "
              "timing)", file=sys.stderr)
        built = standins.build(args.standins)
        for k in given:
            given[k] = given[k] or str(built[k])
    models = ", ".join(f"{k} {v}" for k, v in given.items()) + f", student {args.student}" + \
        (" (boxes and masks: the simulated detector)" if standin else "")
    args.out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in args.stacks}
    from tqdm import tqdm

    jobs = [(seed, name) for seed in args.seeds for name in args.stacks]
    for seed, name in tqdm(jobs, unit="run", desc="stacks x seeds"):
        js = args.out / f"{name}_{seed}.json"
        cmd = [sys.executable, __file__, "--one", name, "--json", str(js),
               "--scene", args.scene, "--seeds", str(seed), "--frames", str(args.frames),
               "--warmup", str(args.warmup), "--student", str(args.student),
               "--standins", str(args.standins), "--out", str(args.out),
               *(("--threads", str(args.threads)) if args.threads else ()),
               *(("--standin",) if standin else ()), "--refine-boxes", args.refine_boxes,
               *(a for k, v in given.items() for a in (f"--{k}", v))]
        subprocess.run(cmd, check=True)
        runs[name].append(json.loads(js.read_text()))
        js.unlink()
    result = {"scene": args.scene, "seeds": args.seeds, "frames": args.frames,
              "refine_boxes": args.refine_boxes,
              "warmup": args.warmup, "threads": args.threads, "models": models,
              "standin": standin, "stacks": [merge(r) for r in runs.values()], "runs": runs}
    js, md = save(args.out, "stacks", result, table(result))
    print(f"wrote {js}, {md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
