"""Training speed at 240x320: the trainer against the bare student step, measured in one run.

1. Bare step: student forward + backward + AdamW step on random tensors (no data, no
   losses beyond a sum), for bf16 autocast on/off and channels_last on/off, so the default
   can be the faster one on this machine.
2. The trainer (`distill.train.trainer.train`) on a synthetic store with data loading,
   hybrid targets, the full objective, logging and checkpointing: samples/s, and its
   overhead over the bare step with the same precision and memory format.
3. Data-loader throughput with N workers divided by the trainer's consumption.

Usage: python benchmarks/bench_train.py [--batch 16] [--steps 6] [--backbone efficientvit_b1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from distill.config import compose
from distill.data.synthetic.generate import generate, job_from_config
from distill.models import StudentConfig, build_student, param_groups
from distill.train.trainer import Hooks, train


def bare_rate(backbone: str, batch: int, steps: int, bf16: bool, channels_last: bool) -> float:
    torch.manual_seed(0)
    model = build_student(StudentConfig(backbone=backbone))
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    model = model.to(memory_format=fmt).train()
    opt = torch.optim.AdamW(param_groups(model, 1e-3))
    x = torch.randn(batch, 3, 240, 320).contiguous(memory_format=fmt)
    times = []
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = model(x)
            loss = out.depth.float().mean() + out.seg_logits.float().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return batch / (sum(times[1:]) / steps)  # the first step warms up


def trainer_rate(store: Path, root: Path, backbone: str, batch: int, steps: int, workers: int,
                 precision: str, channels_last: bool) -> float:
    stamps: list[float] = []
    cfg = compose("train", [
        f"data={store}", f"runs_root={root}", f"model={_model_cfg(backbone)}",
        f"dataset.loader.batch_size={batch}", f"dataset.loader.num_workers={workers}",
        f"trainer.max_steps={steps + 1}", "trainer.freeze_encoder_epochs=0",
        f"trainer.precision={precision}", f"trainer.channels_last={channels_last}",
        "trainer.progress=false", "trainer.val_every_epochs=null", "trainer.log_every_steps=2",
        "trainer.image_every_steps=null", "resume=never"])
    train(cfg, Hooks(on_step_end=lambda step, terms: stamps.append(time.perf_counter())))
    return batch * steps / (stamps[-1] - stamps[0])


def checkpoint_seconds(backbone: str, root: Path) -> float:
    """Time to write one full training checkpoint (model, AdamW moments, RNG, config)."""
    from distill.train import checkpoint as ckpt

    model = build_student(StudentConfig(backbone=backbone))
    opt = torch.optim.AdamW(param_groups(model, 1e-3))
    out = model(torch.randn(1, 3, 64, 96))
    (out.depth.mean() + out.seg_logits.mean()).backward()
    opt.step()
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        ckpt.save(root / f"c{i}.pt", {"model": model.state_dict(),
                                      "optimizer": opt.state_dict(), "rng": ckpt.rng_state()})
        times.append(time.perf_counter() - t0)
    return sorted(times)[1]


def loader_rate(store: Path, batch: int, workers: int, batches: int) -> float:
    from distill.data.dataset import FrameDataset, LoaderConfig, make_loader

    ds = FrameDataset(store, split="train")
    loader = make_loader(ds, LoaderConfig(batch_size=batch, num_workers=workers,
                                          persistent_workers=True))
    it = iter(loader)
    next(it)
    t0 = time.perf_counter()
    n = 0
    for _ in range(batches):
        try:
            b = next(it)
        except StopIteration:  # epochs roll over; persistent workers keep running
            it = iter(loader)
            b = next(it)
        n += b["image"].shape[0]
    return n / (time.perf_counter() - t0)


def _model_cfg(backbone: str) -> str:
    return {"efficientvit_b1": "efficientvit_b1", "mobilenetv3_small_100": "mobilenetv3_small"
            }[backbone]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--epoch-steps", type=int, default=94,
                    help="steps per epoch for the checkpoint cost (1,500 frames / batch 16)")
    ap.add_argument("--backbone", default="efficientvit_b1",
                    choices=["efficientvit_b1", "mobilenetv3_small_100"])
    args = ap.parse_args()
    print(f"{args.backbone}, batch {args.batch}, 240x320, {torch.get_num_threads()} threads")
    rows = {}
    for bf16 in (True, False):
        for cl in (True, False):
            rows[(bf16, cl)] = bare_rate(args.backbone, args.batch, args.steps, bf16, cl)
    base = rows[(False, False)]
    print(f"{'bare step':<34}{'samples/s':>10}{'ratio':>8}")
    for (bf16, cl), r in rows.items():
        label = f"{'bf16' if bf16 else 'fp32'}, {'channels_last' if cl else 'contiguous'}"
        print(f"  {label:<32}{r:>10.2f}{r / base:>8.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "corridor"
        # one epoch longer than the measured steps: no end-of-epoch checkpoint falls inside
        # the window (the checkpoint's share is added below from its own measurement)
        frames = args.batch * (args.steps + 3)
        generate(job_from_config(compose("synth", [
            f"out={store}", f"frames={frames}", f"sequence_length={frames}",
            "val_fraction=0"])), progress=False)
        for (bf16, cl) in [max(rows, key=rows.get)]:
            full = trainer_rate(store, Path(tmp) / "runs", args.backbone, args.batch,
                                args.steps, args.workers, "bf16" if bf16 else "fp32", cl)
            bare = rows[(bf16, cl)]
            ck = checkpoint_seconds(args.backbone, Path(tmp))
            step_s = args.batch / full
            ck_share = ck / (args.epoch_steps * step_s)
            total = bare / full * (1 + ck_share) - 1
            print(f"trainer (data, losses, logging), fastest setting: {full:.2f} samples/s = "
                  f"{full / bare:.2f} of the bare step (overhead {bare / full - 1:+.0%})")
            print(f"checkpoint: {ck:.2f} s each, once per epoch of {args.epoch_steps} steps = "
                  f"{ck_share:+.1%} per step; all together {total:+.0%} "
                  f"(issue target <= +20 %)")
        loader = loader_rate(store, args.batch, args.workers, 30)
        print(f"data loader, {args.workers} workers: {loader:.1f} samples/s = "
              f"{loader / full:.1f}x the trainer's consumption (issue target >= 3)")


if __name__ == "__main__":
    main()
