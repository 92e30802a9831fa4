"""Training-data loading speed: samples/s of FrameDataset at 240x320.

Measures, in one run on one synthetic store: no augmentation in the main process (the
baseline), the deployment augmentation in the main process, and the deployment augmentation
through a DataLoader with N workers; prints each as samples/s and as a ratio to the
baseline. The student's training step rate comes with the trainer; until then the ratio to
it cannot be printed. Usage: python benchmarks/bench_dataset.py [--frames 64] [--workers 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from distill.config import compose
from distill.data.augment import AugConfig
from distill.data.dataset import FrameDataset, LoaderConfig, make_loader
from distill.data.synthetic.generate import generate, job_from_config


def rate_items(ds: FrameDataset, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        ds[i % len(ds)]
    return n / (time.perf_counter() - t0)


def rate_loader(ds: FrameDataset, workers: int, batch: int, batches: int) -> float:
    loader = make_loader(ds, LoaderConfig(batch_size=batch, num_workers=workers,
                                          drop_last=True, persistent_workers=True))
    it = iter(loader)
    next(it)  # start the workers
    t0 = time.perf_counter()
    n = 0
    for _ in range(batches):
        try:
            b = next(it)
        except StopIteration:
            it = iter(loader)
            b = next(it)
        n += b["image"].shape[0]
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "corridor"
        generate(job_from_config(compose("synth", [f"out={out}", f"frames={args.frames}",
                                                   "workers=2"])), progress=False)
        plain = FrameDataset(out, aug=None)
        deploy = FrameDataset(out, aug=AugConfig.preset("deploy"))
        base = rate_items(plain, args.frames)
        aug = rate_items(deploy, args.frames)
        loader = rate_loader(deploy, args.workers, args.batch, max(4, args.frames // args.batch))
    print(f"FrameDataset at 240x320 on a {args.frames}-frame corridor store")
    print(f"{'setting':<40}{'samples/s':>10}{'ratio':>8}")
    print(f"{'no augmentation, main process':<40}{base:>10.1f}{1.0:>8.2f}")
    print(f"{'deploy augmentation, main process':<40}{aug:>10.1f}{aug / base:>8.2f}")
    label = f"deploy augmentation, {args.workers} workers"
    print(f"{label:<40}{loader:>10.1f}{loader / base:>8.2f}")


if __name__ == "__main__":
    main()
