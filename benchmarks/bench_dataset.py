"""Training-data loading speed: samples/s of FrameDataset at 240x320.

Measures, in one run on one synthetic store: no augmentation in the main process (the
baseline), the deployment augmentation in the main process, and the deployment augmentation
through a DataLoader with N workers; prints each as samples/s and as a ratio to the
baseline. Nothing is measured cold: the store's files are read once (page cache), both
main-process settings are warmed on a few items (codec and torchvision set-up) before either
is measured, and the DataLoader's workers are started and each given a batch before the
loader is measured. Every setting is measured over the same samples (one epoch of whole
batches, frames 0..n-1). The loader comes last because its workers prefetch in the
background and would take CPU from a main-process measurement. The student's training step rate
comes with the trainer; until then the ratio to it cannot be printed.
Usage: python benchmarks/bench_dataset.py [--frames 64] [--workers 2] [--batch 8] [--warm 4]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from distill.config import compose
from distill.data.augment import AugConfig
from distill.data.dataset import FrameDataset, LoaderConfig, make_loader
from distill.data.synthetic.generate import generate, job_from_config


def rate_items(ds: FrameDataset, n: int) -> float:
    """Samples/s of ``ds[0] .. ds[n - 1]`` in this process."""
    t0 = time.perf_counter()
    for i in range(n):
        ds[i % len(ds)]
    return n / (time.perf_counter() - t0)


def rate_batches(batches: Iterator, n_batches: int) -> tuple[float, int]:
    """(samples/s, samples) of the next ``n_batches`` batches of a loader iterator."""
    t0 = time.perf_counter()
    n = sum(next(batches)["image"].shape[0] for _ in range(n_batches))
    return n / (time.perf_counter() - t0), n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--warm", type=int, default=4, help="warm-up items per setting")
    args = ap.parse_args()
    n_batches = args.frames // args.batch
    if n_batches < 1:
        raise SystemExit(f"--frames ({args.frames}) must be at least --batch ({args.batch})")
    n = n_batches * args.batch          # every setting is measured over these n samples
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "corridor"
        generate(job_from_config(compose("synth", [f"out={out}", f"frames={args.frames}",
                                                   "workers=2"])), progress=False)
        plain = FrameDataset(out, aug=None)
        deploy = FrameDataset(out, aug=AugConfig.preset("deploy"))
        loader = make_loader(deploy, LoaderConfig(batch_size=args.batch,
                                                  num_workers=args.workers, drop_last=True,
                                                  persistent_workers=True), shuffle=False)
        for f in sorted(out.rglob("*")):   # untimed: the page cache
            if f.is_file():
                f.read_bytes()
        rate_items(plain, args.warm)        # untimed: codecs, torchvision, first allocations
        rate_items(deploy, args.warm)
        base = rate_items(plain, n)
        aug = rate_items(deploy, n)
        warm_it = iter(loader)              # untimed: start the workers, one batch each
        for _ in range(min(max(args.workers, 1), n_batches)):
            next(warm_it)
        batches = iter(loader)              # a fresh epoch (waits for the warm-up prefetch)
        load, n_loaded = rate_batches(batches, n_batches)
        assert n_loaded == n
    print(f"FrameDataset at 240x320 on a {args.frames}-frame corridor store, "
          f"{n} samples per setting after {args.warm} warm-up items")
    print(f"{'setting':<40}{'samples/s':>10}{'ratio':>8}")
    print(f"{'no augmentation, main process':<40}{base:>10.1f}{1.0:>8.2f}")
    print(f"{'deploy augmentation, main process':<40}{aug:>10.1f}{aug / base:>8.2f}")
    label = f"deploy augmentation, {args.workers} workers"
    print(f"{label:<40}{load:>10.1f}{load / base:>8.2f}")


if __name__ == "__main__":
    main()
