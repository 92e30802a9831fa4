"""Training speed on the CPU, measured in one run: what to make the default, and how far from
the compute floor it is.

1. **Compute floor**: the student's training FLOPs per sample (3x the forward FLOPs counted
   by ``torch.utils.flop_counter``) over the measured matmul rate of this machine (a large GEMM,
   fp32 and bf16, with the same threads). ``floor = matmul rate / FLOPs per sample`` is the
   samples/s the step would reach if every FLOP ran at GEMM speed.
2. **Bare step** (student forward + backward + AdamW on random tensors): fp32 / bf16 autocast
   x contiguous / channels_last x eager / ``torch.compile`` (inductor), as samples/s, the
   ratio to fp32 contiguous eager and the fraction of the floor.
3. **Batch size** for the fastest setting.
4. **Threads against loader workers**: the full trainer (data loading, hybrid targets, the
   objective, logging) with each combination of intra-op threads and loader workers.
5. Where the time goes: the top operators of one bare step (torch.profiler), so a gap to the
   floor has a measured reason.

Usage: python benchmarks/bench_train.py [--size 120 160] [--batch 16] [--steps 4] [--rounds 4]
       [--no-compile] [--json out.json]

Settings are measured round-robin (``--rounds`` passes of ``--steps`` steps each, the median
step time), so that a machine whose speed drifts (shared cores) favours none of them.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from distill.config import compose
from distill.data.synthetic.generate import generate, job_from_config
from distill.models import StudentConfig, build_student, param_groups
from distill.train.trainer import Hooks, train


def training_flops(backbone: str, size: tuple[int, int], batch: int = 2) -> float:
    """FLOPs of one training sample: 3x the forward FLOPs counted by torch (the backward of
    a convolution or matmul costs two forwards: the input and the weight gradients).

    The backward is not counted directly: torch's FlopCounterMode counts a grouped
    convolution's backward as if it were dense (a depthwise 3x3 conv over 64 channels comes
    out 32x too high), and EfficientViT is full of depthwise convolutions."""
    from torch.utils.flop_counter import FlopCounterMode

    model = build_student(StudentConfig(backbone=backbone)).train()
    x = torch.randn(batch, 3, *size)
    with FlopCounterMode(display=False) as counter:
        model(x)
    return 3.0 * counter.get_total_flops() / batch


def matmul_rate(dtype: torch.dtype, n: int = 2048, reps: int = 5) -> float:
    """FLOP/s of an n x n GEMM (the best of ``reps``)."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    torch.mm(a, b)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        torch.mm(a, b)
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n ** 3 / best


class BareStep:
    """Student forward + backward + AdamW on random tensors in one setting."""

    def __init__(self, backbone: str, size: tuple[int, int], batch: int, bf16: bool,
                 channels_last: bool, compiled: bool):
        torch.manual_seed(0)
        fmt = torch.channels_last if channels_last else torch.contiguous_format
        self.model = build_student(StudentConfig(backbone=backbone)).to(memory_format=fmt)
        self.model.train()
        self.opt = torch.optim.AdamW(param_groups(self.model, 1e-3, 1.0))
        self.fwd = torch.compile(self.model) if compiled else self.model
        self.x = torch.randn(batch, 3, *size).contiguous(memory_format=fmt)
        self.bf16, self.batch = bf16, batch
        self.warmup_s = self.step() + self.step()   # compilation, for torch.compile

    def step(self) -> float:
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            out = self.fwd(self.x)
            loss = out.depth.float().mean() + out.seg_logits.float().mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return time.perf_counter() - t0


def interleaved_rates(steps: dict, rounds: int, per_round: int) -> dict:
    """Samples/s of each setting: the median step time over ``rounds`` round-robin passes of
    ``per_round`` steps each, so that the machine's drift hits every setting alike."""
    times: dict = {k: [] for k in steps}
    for _ in range(rounds):
        for k, s in steps.items():
            times[k] += [s.step() for _ in range(per_round)]
    return {k: steps[k].batch / sorted(v)[len(v) // 2] for k, v in times.items()}


def trainer_rate(store: Path, root: Path, size: tuple[int, int], batch: int, steps: int,
                 workers: int, threads: int, precision: str, channels_last: bool,
                 compiled: bool) -> float:
    """Samples/s of the full trainer between its second and last step."""
    stamps: list[float] = []
    cfg = compose("train", [
        f"data={store}", f"runs_root={root}", f"dataset.size=[{size[0]},{size[1]}]",
        f"dataset.loader.batch_size={batch}", f"dataset.loader.num_workers={workers}",
        f"trainer.max_steps={steps + 2}", f"trainer.threads={threads}",
        f"trainer.precision={precision}", f"trainer.channels_last={channels_last}",
        f"trainer.compile={compiled}", "trainer.progress=false",
        "trainer.val_every_epochs=null", "trainer.log_every_steps=10",
        "trainer.image_every_steps=null", "resume=never", f"experiment=w{workers}t{threads}"])
    train(cfg, Hooks(on_step_end=lambda step, terms: stamps.append(time.perf_counter())))
    return batch * steps / (stamps[-1] - stamps[1])


def top_ops(backbone: str, size: tuple[int, int], batch: int, bf16: bool,
            channels_last: bool, k: int = 8) -> list[tuple[str, float]]:
    """(operator, share of the step's CPU time) for the ``k`` largest, one bare step."""
    from torch.profiler import ProfilerActivity, profile

    model = build_student(StudentConfig(backbone=backbone))
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    model = model.to(memory_format=fmt).train()
    x = torch.randn(batch, 3, *size).contiguous(memory_format=fmt)
    for prof_on in (False, True):
        if prof_on:
            ctx = profile(activities=[ProfilerActivity.CPU])
        else:
            import contextlib

            ctx = contextlib.nullcontext()
        with ctx as prof:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                out = model(x)
                loss = out.depth.float().mean() + out.seg_logits.float().mean()
            loss.backward()
    events = [e for e in prof.key_averages() if e.key.startswith("aten::")]
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    ranked = sorted(events, key=lambda e: -e.self_cpu_time_total)[:k]
    return [(e.key, e.self_cpu_time_total / total) for e in ranked]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=2, default=[120, 160], metavar=("H", "W"),
                    help="input size (default: the sim rig's 120x160, the specialist's)")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--batches", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--steps", type=int, default=4, help="steps per setting and round")
    ap.add_argument("--rounds", type=int, default=4, help="round-robin passes over the settings")
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--no-compile", action="store_true", help="leave torch.compile out")
    ap.add_argument("--backbone", default="efficientvit_b1")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args()
    size = tuple(args.size)
    torch.set_num_threads(args.threads)
    report: dict = {"size": list(size), "batch": args.batch, "threads": args.threads,
                    "backbone": args.backbone}

    flops = training_flops(args.backbone, size)
    rates = {"fp32": matmul_rate(torch.float32), "bf16": matmul_rate(torch.bfloat16)}
    best_rate = max(rates.values())
    floor = best_rate / flops
    report.update(flops_per_sample=flops, matmul_flops={k: v for k, v in rates.items()},
                  floor_samples_per_s=floor)
    print(f"{args.backbone} at {size[0]}x{size[1]}, {args.threads} threads")
    print(f"training FLOPs per sample (3x forward): {flops / 1e9:.2f} GFLOP")
    print(f"matmul rate: fp32 {rates['fp32'] / 1e9:.1f} GFLOP/s, bf16 "
          f"{rates['bf16'] / 1e9:.1f} GFLOP/s -> compute floor {floor:.1f} samples/s")

    print(f"\nbare step, batch {args.batch}{'':<14}{'samples/s':>10}{'ratio':>8}"
          f"{'of floor':>10}{'warm-up s':>11}")
    steps = {}
    for compiled in ((False,) if args.no_compile else (False, True)):
        for bf16 in (False, True):
            for cl in (False, True):
                try:
                    steps[(bf16, cl, compiled)] = BareStep(args.backbone, size, args.batch, bf16,
                                                           cl, compiled)
                except Exception as err:  # a backend that cannot compile here: say so
                    print(f"  {'compile' if compiled else 'eager'} bf16={bf16} cl={cl}: "
                          f"failed ({type(err).__name__}: {str(err)[:120]})")
    grid = interleaved_rates(steps, args.rounds, args.steps)
    base = grid[(False, False, False)]
    rows = []
    for (bf16, cl, compiled), r in grid.items():
        warm = steps[(bf16, cl, compiled)].warmup_s
        label = (f"{'bf16' if bf16 else 'fp32'}, {'channels_last' if cl else 'contiguous'}, "
                 f"{'compile' if compiled else 'eager'}")
        print(f"  {label:<38}{r:>10.2f}{r / base:>8.2f}{r / floor:>10.2f}{warm:>11.1f}")
        rows.append({"bf16": bf16, "channels_last": cl, "compile": compiled,
                     "samples_per_s": r, "ratio": r / base, "of_floor": r / floor,
                     "of_fp32_floor": r / (rates["fp32"] / flops), "warmup_s": warm})
    report["bare"] = rows
    bf16, cl, compiled = max(grid, key=grid.get)
    fastest = (f"{'bf16' if bf16 else 'fp32'}, {'channels_last' if cl else 'contiguous'}, "
               f"{'compile' if compiled else 'eager'}")
    report["fastest"] = {"bf16": bf16, "channels_last": cl, "compile": compiled}
    fp32_floor = rates["fp32"] / flops
    print(f"fastest: {fastest} (at the fp32 GEMM rate the floor would be {fp32_floor:.1f} "
          f"samples/s: {grid[(bf16, cl, compiled)] / fp32_floor:.2f} of it)")
    steps.clear()

    print(f"\nbatch size ({fastest}){'':<6}{'samples/s':>10}{'of floor':>10}")
    by_batch = {b: BareStep(args.backbone, size, b, bf16, cl, compiled) for b in args.batches}
    report["batches"] = interleaved_rates(by_batch, args.rounds, args.steps)
    for b, r in report["batches"].items():
        print(f"  batch {b:<30}{r:>10.2f}{r / floor:>10.2f}")
    by_batch.clear()

    print(f"\nfull trainer, batch {args.batch} ({fastest}){'':<2}{'samples/s':>10}"
          f"{'of bare':>9}{'of floor':>10}")
    report["trainer"] = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "route"
        frames = args.batch * (args.steps + 4)
        generate(job_from_config(compose("synth", [
            f"out={store}", "scene=nav_corridor_pillars", f"frames={frames}",
            f"sequence_length={frames}", "val_fraction=0", f"rig.height={size[0]}",
            f"rig.width={size[1]}"])), progress=False)
        bare = grid[(bf16, cl, compiled)]
        for threads, workers in ((args.threads, 0), (args.threads, 1), (args.threads, 2),
                                 (max(args.threads - 1, 1), 1)):
            r = trainer_rate(store, Path(tmp) / "runs", size, args.batch, args.steps, workers,
                             threads, "bf16" if bf16 else "fp32", cl, compiled)
            report["trainer"].append({"threads": threads, "workers": workers,
                                      "samples_per_s": r, "of_bare": r / bare,
                                      "of_floor": r / floor})
            print(f"  {threads} threads, {workers} loader workers{'':<14}{r:>10.2f}"
                  f"{r / bare:>9.2f}{r / floor:>10.2f}")
        torch.set_num_threads(args.threads)

    ops = top_ops(args.backbone, size, args.batch, bf16, cl)
    report["top_ops"] = ops
    print("\nwhere a bare step's CPU time goes (self time, eager):")
    for name, share in ops:
        print(f"  {name:<40}{100 * share:>6.1f} %")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=str))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
