"""Whose labels should drive the class-aware inflation: the student's head, a detector
(P2), the detector refined by the event-triggered segmenter (P3), or the truth?

Live synthetic replays (distill run's SyntheticSource) of a scene with pedestrians at each
seed, through the class-aware configurations (A5, L+D+dyn) with the student bundle as the
depth model, once per label source (``semantics.kind``):

- ``student``: the bundle's own segmentation head (``semantics.kind=none``);
- ``detector``: the simulated detector's boxes (``sim``, distill/data/synthetic/detector.py);
- ``detector+seg``: its boxes refined into masks by the simulated segmenter when the event
  trigger fires, carried by the boxes between events (``sim`` with ``refine=true``): an
  event refines its own boxes (``refine_boxes=event``, the default);
- ``detector+seg all``: the same, every box refined at every event (``refine_boxes=all``);
- ``truth``: the render's own labels (``truth``), the bound.

Per (configuration, label source): the mean and the min-max over seeds of person precision
(lethal cells labelled person within one cell of a true person), person recall, the cells
labelled person, precision, seen recall, flicker, the mean inflation radius, and for the
detector rows the trigger rate (docs/runtime.md, "Detector labels against the truth").

Writes ``<out>/semantics.json`` (every seed too) and ``<out>/semantics.md`` (printed).

Usage: python benchmarks/bench_semantics.py [--scene lobby] [--seeds 61 62 63 64 65]
    [--frames 90] [--bundle export/site_u] [--configs A5] [--out runs/bench_semantics]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from distill.core.errors import InputError
from distill.eval.replay import SyntheticSource, build_semantics, replay
from distill.runtime.backend import OnnxBackend

sys.path.insert(0, str(Path(__file__).parent))
from results import save  # noqa: E402

LABELS = {"student": {"kind": "none"}, "detector": {"kind": "sim"},
          "detector+seg": {"kind": "sim", "refine": True},
          "detector+seg all": {"kind": "sim", "refine": True, "refine_boxes": "all"},
          "truth": {"kind": "truth"}}
# (key in a configuration's summary, its column, percent?)
COLUMNS = (("people.precision", "person precision", True),
           ("people.recall", "person recall", True),
           ("people.cells", "person cells", False),
           ("precision", "precision", True),
           ("recall_seen", "seen recall", True),
           ("flicker", "flicker", False),
           ("inflation_m", "infl. m", False))


def _get(summary: dict[str, Any], key: str) -> float | None:
    v: Any = summary
    for k in key.split("."):
        v = (v or {}).get(k)
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def spread(values: list[float | None], pct: bool) -> str:
    """``mean [min-max]`` over the seeds that have a value."""
    v = [x for x in values if x is not None]
    if not v:
        return "-"
    s = 100 if pct else 1
    fmt = (lambda x: f"{s * x:.1f}") if pct or max(map(abs, v)) >= 10 else \
        (lambda x: f"{x:.3g}")
    mean = sum(v) / len(v)
    return f"{fmt(mean)}{' %' if pct else ''} [{fmt(min(v))}-{fmt(max(v))}]"


def run(args: argparse.Namespace) -> dict[str, Any]:
    if not Path(args.bundle).exists():
        raise InputError(f"--bundle {args.bundle}: no such export bundle (distill export "
                         "checkpoint=... writes one)")
    backend = OnnxBackend(args.bundle)
    seeds: dict[str, dict[str, dict[str, Any]]] = {lab: {} for lab in LABELS}
    jobs = [(seed, lab) for seed in args.seeds for lab in LABELS]
    for seed, lab in tqdm(jobs, unit="replay", desc=f"{args.scene} x {len(args.seeds)} seeds"):
        src = SyntheticSource(args.scene, args.frames, seed)
        sem = build_semantics(LABELS[lab], seed)
        res = replay(src, list(args.configs), backend, "L", progress=False, semantics=sem)
        seeds[lab][str(seed)] = {"configs": {c: res["configs"][c] for c in args.configs},
                                 "semantics": res.get("semantics")}
    return {"scene": args.scene, "seeds": list(args.seeds), "frames": args.frames,
            "bundle": str(args.bundle), "configs": list(args.configs), "runs": seeds}


def table(result: dict[str, Any]) -> str:
    n = len(result["seeds"])
    lines = [f"{result['scene']}, seeds {', '.join(map(str, result['seeds']))}, "
             f"{result['frames']} frames each, depth: {result['bundle']}; mean [min-max] "
             f"over the {n} seeds", ""]
    head = ["config", "labels"] + [c for _, c, _ in COLUMNS] + ["segmenter on"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in result["configs"]:
        for lab, per_seed in result["runs"].items():
            runs = list(per_seed.values())
            row = [c, lab] + [spread([_get(r["configs"][c], k) for r in runs], pct)
                              for k, _, pct in COLUMNS]
            rates = [(r["semantics"] or {}).get("trigger_rate") for r in runs]
            row.append(spread(rates, True) if any(x is not None for x in rates) else "-")
            lines.append("| " + " | ".join(row) + " |")
    for c in result["configs"]:
        lines += ["", f"{c}, person precision / recall per seed:", "",
                  "| seed | " + " | ".join(result["runs"]) + " |",
                  "|" + "---|" * (len(result["runs"]) + 1)]
        for seed in map(str, result["seeds"]):
            cells = []
            for per_seed in result["runs"].values():
                s = per_seed[seed]["configs"][c]
                p, r = _get(s, "people.precision"), _get(s, "people.recall")
                cells.append("-" if p is None and r is None else
                             f"{'-' if p is None else f'{100 * p:.1f}'} / "
                             f"{'-' if r is None else f'{100 * r:.1f}'} %")
            lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="lobby")
    ap.add_argument("--seeds", type=int, nargs="+", default=[61, 62, 63, 64, 65])
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--bundle", default="export/site_u",
                    help="the student's export bundle (depth and its segmentation head)")
    ap.add_argument("--configs", nargs="+", default=["A5"])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_semantics"))
    args = ap.parse_args(argv)
    result = run(args)
    js, md = save(args.out, "semantics", result, table(result))
    print(f"wrote {js}, {md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
