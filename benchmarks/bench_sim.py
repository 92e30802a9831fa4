"""What a closed-loop table costs: one control step's time split and the episode rate.

Runs a few seeded episodes per depth source on the default `distill sim` corridor (12 m,
three pillars, 160x120 camera) and prints, per source: the mean wall time of a control step
split into rendering the sensors, network inference, the fusion runtime, the global planner
and MPPI (each as a
share of the step), steps per episode, episodes per minute, and the projected wall time of
a 10-seed table row. Everything is measured in this run, on this machine.

Usage: python benchmarks/bench_sim.py [--seeds 2] [--sources gt,teacher] [--bundle export/v9]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from distill.config import compose
from distill.sim.closed_loop import run_all

PARTS = ("render", "inference", "runtime", "planner", "mppi")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--sources", default="gt,teacher")
    ap.add_argument("--bundle", default=None, help="export bundle for the student source")
    ap.add_argument("--samples", type=int, default=256, help="MPPI samples")
    args = ap.parse_args()
    sources = [s for s in args.sources.split(",") if s]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in sources:
            over = [f"sources=[{s}]", f"seeds={args.seeds}", "gif=false", f"out={tmp}/{s}",
                    f"mppi.samples={args.samples}"]
            if args.bundle:
                over.append(f"bundle={args.bundle}")
            t0 = time.perf_counter()
            res = run_all(compose("sim", over), progress=False)
            wall = time.perf_counter() - t0
            summ = res["summary"][f"source / {s}"]
            steps = sum(e["steps"] for e in res["episodes"])
            rows.append((s, summ, steps / len(res["episodes"]), wall / len(res["episodes"])))
    print(f"closed loop, {args.seeds} episodes per source, MPPI {args.samples} samples x "
          f"{compose('sim', []).mppi.horizon} steps")
    head = (f"{'source':<9}{'ms/step':>9}" + "".join(f"{p:>13}" for p in PARTS)
            + f"{'steps/ep':>10}{'s/episode':>11}{'ep/min':>8}{'10 seeds':>10}")
    print(head)
    for s, summ, steps, per_ep in rows:
        ms = summ["ms_per_step"]
        total = sum(ms.values())
        parts = "".join(f"{ms.get(p, 0.0):>6.1f} ({ms.get(p, 0.0) / total:>3.0%})" for p in PARTS)
        print(f"{s:<9}{total:>9.1f}{parts}{steps:>10.0f}{per_ep:>11.1f}{60 / per_ep:>8.1f}"
              f"{10 * per_ep / 60:>8.1f} min")
    print("(ms/step is the mean wall time of one control step; a 10-second episode at dt 0.1 s"
          " is 100 steps. Success and collisions are in distill sim's table, not here.)")


if __name__ == "__main__":
    main()
