"""Synthetic data generation speed at 240x320 with every modality.

Prints frames/s in one process and with N worker processes (the speed-up is the ratio of
the two, measured in this run), where a worker's time goes (ray casting, the other sensors
and shading, PNG encoding and writing, statistics) and the projected time for the demo's
data set. Usage: python benchmarks/bench_synth.py [--frames 96] [--workers 2] [--scene corridor]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from distill.config import compose
from distill.data.synthetic.generate import generate, job_from_config


def measure(scene: str, frames: int, workers: int, root: Path) -> dict:
    cfg = compose("synth", [f"out={root / f'{scene}_{workers}'}", f"frames={frames}",
                            f"scene={scene}", f"workers={workers}", "overwrite=true"])
    return generate(job_from_config(cfg), progress=False)["timing"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=96)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scene", default="corridor")
    ap.add_argument("--demo-frames", type=int, default=1500,
                    help="frames of the end-to-end demo's data sets (issue target: < 120 s)")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        one = measure(args.scene, args.frames, 1, Path(tmp))
        many = measure(args.scene, args.frames, args.workers, Path(tmp))
    speedup = many["frames_per_s"] / one["frames_per_s"]
    demo_s = args.demo_frames / many["frames_per_s"]
    print(f"scene {args.scene}, {args.frames} frames at 240x320, every modality")
    print(f"{'processes':<12}{'frames/s':>10}{'ratio':>8}")
    print(f"{1:<12}{one['frames_per_s']:>10.2f}{1.0:>8.2f}")
    print(f"{args.workers:<12}{many['frames_per_s']:>10.2f}{speedup:>8.2f}")
    print("time share per frame: " + ", ".join(f"{k} {v:.0%}" for k, v in one["share"].items()))
    print(f"projected: {args.demo_frames} frames in {demo_s:.0f} s with {args.workers} workers "
          f"(target 120 s: {'met' if demo_s <= 120 else 'NOT met'})")
    if args.json:
        args.json.write_text(json.dumps({"one": one, "many": many, "speedup": speedup,
                                         "demo_projected_s": demo_s}, indent=2))


if __name__ == "__main__":
    main()
