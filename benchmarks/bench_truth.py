"""The truth table: L, L+S and L+D scored against the truth per depth model and variant.

Live synthetic replays (distill run's SyntheticSource) of each scene at each seed, for each
depth model (``teacher``: the simulated teacher through backend labels, as ``distill run``
does by default; ``--bundle NAME=PATH``: an export bundle through ONNX Runtime) and each
variant (a named set of safeguards./calibration. overrides applied to every configuration,
``base`` = none). The runtime gets labels only from the model (``--labels model``, what a
robot has) unless ``--labels truth`` hands it the world's (an oracle). Every (scene,
seed) is rendered once into memory and replayed through all pipelines; configurations
without learned depth (L, L+S) depend on neither model nor variant and run once per (scene,
seed). Per (model, variant, scene, configuration): the
mean over seeds and the min-max over seeds of precision, precision within one cell, seen
recall and its ratio to L, observable recall, jitter, flicker and its ratio to L, and the
false cells per frame by source, class and cause (docs/runtime.md, "The truth table").

Writes ``<out>/truth.json`` (stable keys, every seed too) and ``<out>/truth.md`` (printed).

A scene whose path runs through its hazards (``hazard_route``: each seed is a layout) is
replayed along a closed-loop drive of true depth under L+D instead (``--drive-every``).

Usage: python benchmarks/bench_truth.py [--scenes corridor glass_corridor lobby]
    [--seeds 11 12 13] [--frames 90] [--models teacher] [--bundle v9=export/v9]
    [--variant floor safeguards.floor_margin=0.3]
    [--variant persist "safeguards.persistence=[3,5]"] [--labels model|truth]
    [--out runs/bench_truth]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from distill.config import compose, runtime_base
from distill.eval.replay import (
    FrameListSource,
    LabelBackend,
    SyntheticSource,
    replay,
)
from distill.eval.truth import CAUSES, CLASS_KEYS, PERSISTED_ORIGINS, SOURCES
from distill.runtime.pipeline import CONFIGS

sys.path.insert(0, str(Path(__file__).parent))
from results import save  # noqa: E402

REFERENCE = "L"
VARIANT_GROUPS = ("safeguards.", "calibration.", "runtime.costmap.lidar_clears_depth")
# the safeguards that change a sensor's own points (L+S too): a variant with one of them
# replays the configurations without learned depth as well
SENSOR_KEYS = ("safeguards.tof_edge_ratio", "runtime.costmap.lidar_clears_depth")


def sensor_variant(overrides: list[str]) -> bool:
    return any(o.split("=", 1)[0].lstrip("+") in SENSOR_KEYS for o in overrides)
# (key, what the table calls it, percent?) in the order of truth.md's tables
SCALARS = (
    ("precision", "precision (lethal cells that are true cells)", True),
    ("precision_1cell", "precision within one cell", True),
    ("recall_seen", "seen recall (of the true cells any sensor of the robot could see)", True),
    ("recall_seen_vs_L", "seen recall / L's", False),
    ("recall_observable", "observable recall (of what the configuration's own sensors "
                          "could see)", True),
    ("jitter", "jitter (changed lethal cells / lethal cells, between frames)", False),
    ("flicker", "flicker (the part of jitter in cells covered in both frames)", False),
    ("flicker_vs_L", "flicker / L's", False),
    ("false_cells", "false lethal cells per frame", False),
    ("occupied", "lethal cells per frame", False),
)
GROUPS = {"false_by_source": SOURCES, "false_by_class": CLASS_KEYS,
          "false_by_cause": CAUSES, "persisted_by_source": PERSISTED_ORIGINS}


class MemoBackend:
    """A depth model whose output is kept per cached frame (keyed by its rgb array, which
    the cached frames share), so each variant does not run the network again."""

    def __init__(self, backend: Any):
        self.backend, self.name = backend, getattr(backend, "name", "model")
        self.memo: dict[int, tuple[Any, Any]] = {}

    @property
    def kind(self) -> str | None:
        return getattr(self.backend, "kind", None)

    def infer(self, rgb: Any) -> Any:
        hit = self.memo.get(id(rgb))
        if hit is None or hit[0] is not rgb:
            hit = (rgb, self.backend.infer(rgb))
            self.memo[id(rgb)] = hit
        return hit[1]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Columns: see docs/runtime.md, 'The truth table'.")
    ap.add_argument("--scenes", nargs="+", default=["corridor", "glass_corridor", "lobby"],
                    help="synthetic scenes (conf/scene/)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[11, 12, 13],
                    help="world seeds: the mean and the min-max are over these")
    ap.add_argument("--frames", type=int, default=90, help="frames per replay (at 30 fps)")
    ap.add_argument("--start", type=int, default=0, help="first frame of the trajectory")
    ap.add_argument("--size", nargs=2, type=int, default=None, metavar=("H", "W"),
                    help="camera size (default: conf/synth.yaml's rig, 240 x 320)")
    ap.add_argument("--configs", nargs="+", default=["L", "L+S", "L+D"],
                    help="runtime configurations (L, the reference, is always run)")
    ap.add_argument("--models", nargs="*", default=["teacher"],
                    help="'teacher' (the simulated teacher through backend labels) or none")
    ap.add_argument("--bundle", action="append", default=[], metavar="NAME=PATH",
                    help="an export bundle run through ONNX Runtime (repeatable)")
    ap.add_argument("--variant", action="append", nargs="+", default=[],
                    metavar=("NAME", "KEY=VALUE"),
                    help="a named set of safeguards.* / calibration.* overrides for every "
                         "configuration (repeatable); 'base' (none) is always included")
    ap.add_argument("--scene-override", nargs="*", default=[], metavar="scene.KEY=VALUE",
                    help="scene.* overrides for every scene (scene.kinds=[low_box,bench])")
    ap.add_argument("--drive-every", type=int, default=3,
                    help="scenes whose path runs through hazards (hazard_route: the seed is "
                         "the layout) are replayed along a closed-loop drive of true depth "
                         "under L+D, every n-th control step (10 Hz)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_truth"),
                    help="folder for truth.json and truth.md (default runs/bench_truth)")
    ap.add_argument("--labels", choices=["model", "truth"], default="model",
                    help="where the runtime gets its labels: model (the depth model's head "
                         "only; the simulated teacher has none: what a robot has) or truth "
                         "(the world's, an oracle; the rows are named so)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap.parse_args(argv)


def variants_of(specs: list[list[str]]) -> dict[str, list[str]]:
    """``--variant NAME k=v ...`` -> {name: overrides}, ``base`` first (no overrides)."""
    out: dict[str, list[str]] = {"base": []}
    for spec in specs:
        name, over = spec[0], list(spec[1:])
        if "=" in name:
            raise SystemExit(f"--variant {' '.join(spec)}: the first word is the variant's "
                             f"name, e.g. --variant floor safeguards.floor_margin=0.3")
        if name == "base" and over:
            raise SystemExit("--variant base: base is the composed defaults, without overrides")
        if name in out and name != "base":
            raise SystemExit(f"--variant {name}: given twice")
        bad = [o for o in over if "=" not in o or not o.lstrip("+~").startswith(VARIANT_GROUPS)]
        if bad:
            raise SystemExit(f"--variant {name}: {bad}: overrides must be key=value under "
                             f"{' or '.join(g.rstrip('.') for g in VARIANT_GROUPS)}")
        out[name] = over
    return out


def models_of(args: argparse.Namespace) -> dict[str, dict[str, str]]:
    models: dict[str, dict[str, str]] = {}
    for m in args.models:
        if m != "teacher":
            raise SystemExit(f"--models {m}: only 'teacher'; give students as --bundle NAME=PATH")
        models["teacher"] = {"kind": "labels"}
    for b in args.bundle:
        name, sep, path = b.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"--bundle {b}: expected NAME=PATH")
        if name in models:
            raise SystemExit(f"--bundle {b}: the model name {name} is taken")
        if not Path(path).exists():
            raise SystemExit(f"--bundle {b}: {path} does not exist")
        models[name] = {"kind": "onnx", "path": path}
    return models


def seed_metrics(s: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    """One replay's numbers for one configuration (``ref``: L's in the same frames)."""
    def ratio(k: str) -> float | None:
        a, b = s.get(k), ref.get(k)
        return None if a is None or not b else a / b

    out = {"precision": s["precision"], "precision_1cell": s["precision_1cell"],
           "recall_seen": s["recall_seen"], "recall_seen_vs_L": ratio("recall_seen"),
           "recall_observable": s["recall_observable"], "jitter": s["jitter"],
           "flicker": s["flicker"], "flicker_vs_L": ratio("flicker"),
           "false_cells": s["false_cells"], "occupied": s["occupied_mean"],
           "recall": s["recall"], "learned_fraction": s["learned_fraction"]}
    out.update({g: dict(s[g]) for g in GROUPS})
    return out


def aggregate(per_seed: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Mean, min and max over seeds of every number (nested groups alike); None values
    (nothing to count in a replay) are left out."""
    def over(values: list[Any], fn) -> Any:
        if values and isinstance(values[0], dict):
            return {k: over([v[k] for v in values], fn) for k in values[0]}
        v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
        return fn(v) if v else None

    runs = list(per_seed.values())
    return {"mean": over(runs, lambda v: sum(v) / len(v)), "min": over(runs, min),
            "max": over(runs, max), "per_seed": per_seed}


def drive_poses(scene: str, seed: int, size: tuple[int, int] | None, every: int,
                scene_over: tuple[str, ...] = ()
                ) -> list[tuple[float, tuple[float, float, float]]]:
    """(t, pose) of a closed-loop drive with true depth under L+D through layout ``seed``
    of ``scene`` (episode seed ``seed``), every ``every``-th control step: the poses a robot
    visits on a route whose path runs through its hazards."""
    from omegaconf import OmegaConf

    from distill.config import to_dataclass
    from distill.runtime.pipeline import FusionPipeline
    from distill.sim.closed_loop import build_world, pipeline_config
    from distill.sim.controller import MppiConfig
    from distill.sim.episode import EpisodeConfig, run_episode
    from distill.sim.robot import RobotConfig
    from distill.sim.sources import DepthSource

    over = [f"scene={scene}", "config=L+D", *scene_over]
    if size is not None:
        over += [f"rig.height={int(size[0])}", f"rig.width={int(size[1])}"]
    cfg = compose("sim", over)
    robot = to_dataclass(RobotConfig, OmegaConf.to_container(cfg.robot), "sim.robot")
    mppi = to_dataclass(MppiConfig, OmegaConf.to_container(cfg.mppi), "sim.mppi")
    ep = to_dataclass(EpisodeConfig, OmegaConf.to_container(cfg.episode), "sim.episode")
    world = build_world(cfg, seed, seed)
    src = DepthSource("gt", None, world.cfg.teacher.kind)
    res = run_episode(world, src, FusionPipeline(pipeline_config("L+D", robot.radius,
                                                                 runtime_base(cfg, "sim")),
                                                 src.backend), robot, mppi, ep, seed)
    return [(k * ep.dt, tuple(float(v) for v in res.trajectory[k]))
            for k in range(0, len(res.trajectory) - 1, max(1, int(every)))]


def bench(args: argparse.Namespace) -> dict[str, Any]:
    variants = variants_of(args.variant)
    models = models_of(args)
    configs = list(dict.fromkeys([REFERENCE, *args.configs]))
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown:
        raise SystemExit(f"--configs {unknown}: known configurations {list(CONFIGS)}")
    shared = [c for c in configs if not CONFIGS[c]["use_learned"]]
    learned = [c for c in configs if CONFIGS[c]["use_learned"]]
    if learned and not models:
        raise SystemExit(f"configs {learned} need a depth model: --models teacher or --bundle")
    # the pipeline settings as distill run builds them, once per variant
    bases = {v: runtime_base(compose("run", over), "run") for v, over in variants.items()}
    backends: dict[str, Any] = {}
    for m, spec in models.items():
        if spec["kind"] == "onnx":
            from distill.runtime.backend import build_backend

            backends[m] = build_backend("onnx", spec["path"])
    size = tuple(args.size) if args.size else None
    seeds = [int(s) for s in args.seeds]
    runs_per = 1 + (1 if shared else 0) + (len(models) * len(variants) if learned else 0) + \
        (sum(sensor_variant(o) for o in variants.values()) if shared else 0)
    bar = tqdm(total=len(args.scenes) * len(seeds) * runs_per, desc="truth", unit="run",
               disable=args.no_progress or None)
    t0 = time.perf_counter()
    timing = {"render_s": 0.0, "replay_s": 0.0}
    # raw[model][variant][scene][config][seed]
    raw: dict = {m: {v: {sc: {c: {} for c in configs} for sc in args.scenes}
                     for v in variants} for m in models}
    truth_mode = {}
    image_size = None
    for scene in args.scenes:
        for seed in seeds:
            bar.set_postfix_str(f"{scene} seed {seed}: render")
            t = time.perf_counter()
            scene_over = tuple(args.scene_override)
            if "layout_seed" in compose("synth", [f"scene={scene}", "out=x"]).scene:
                poses = drive_poses(scene, seed, size, args.drive_every, scene_over)
                live = SyntheticSource(scene, args.frames, seed, size, args.start, poses,
                                       (*scene_over, f"scene.layout_seed={seed}"))
            else:
                live = SyntheticSource(scene, args.frames, seed, size, args.start,
                                       scene_overrides=scene_over)
            src = FrameListSource.of(live)
            timing["render_s"] += time.perf_counter() - t
            image_size = list(src.cached[0][0].rgb.shape[:2])
            bar.update()
            t = time.perf_counter()
            bar.set_postfix_str(f"{scene} seed {seed}: {'+'.join(shared)}")
            ref_run = replay(src, shared, None, REFERENCE, base=bases["base"],
                             progress=False) if shared else None
            bar.update(1 if shared else 0)
            truth_mode[scene] = (ref_run or {}).get("truth_mode")
            runs = {}
            sensor_runs = {}
            for v in variants:
                if shared and sensor_variant(variants[v]):
                    bar.set_postfix_str(f"{scene} seed {seed}: {'+'.join(shared)} {v}")
                    sensor_runs[v] = replay(src, shared, None, REFERENCE, base=bases[v],
                                            progress=False)
                    bar.update()
            for m in models if learned else ():
                backend = LabelBackend(src.teacher_kind) if models[m]["kind"] == "labels" \
                    else MemoBackend(backends[m])
                for v in variants:
                    bar.set_postfix_str(f"{scene} seed {seed}: {m} {v}")
                    runs[m, v] = replay(src, learned, backend, learned[0], base=bases[v],
                                        progress=False, labels=args.labels)
                    bar.update()
            ref = ref_run["configs"][REFERENCE]
            for m in models:
                for v in variants:
                    for c in configs:
                        s = runs[m, v]["configs"][c] if c not in shared else \
                            sensor_runs.get(v, ref_run)["configs"][c]
                        raw[m][v][scene][c][str(seed)] = seed_metrics(s, ref)
            timing["replay_s"] += time.perf_counter() - t
            del src, runs
    bar.close()
    results = {m: {v: {sc: {c: aggregate(raw[m][v][sc][c]) for c in configs}
                       for sc in args.scenes} for v in variants} for m in models}
    return {"bench": "bench_truth", "scenes": list(args.scenes), "seeds": seeds,
            "frames": int(args.frames), "start": int(args.start), "size": image_size,
            "configs": configs, "shared_configs": shared, "reference": REFERENCE,
            "models": models, "variants": variants, "truth_mode": truth_mode,
            "labels": args.labels,
            "metrics": [k for k, _, _ in SCALARS] + ["recall", "learned_fraction",
                                                      *GROUPS],
            "wall_s": time.perf_counter() - t0, "timing": timing, "results": results}


def _cell(agg: dict[str, Any], key: str, pct: bool) -> str:
    mean, lo, hi = (agg[k].get(key) for k in ("mean", "min", "max"))
    if mean is None:
        return "-"
    f = (lambda x: f"{100 * x:.1f}") if pct else (lambda x: f"{x:.3g}" if abs(x) < 100
                                                   else f"{x:.0f}")
    return f"{f(mean)} ({f(lo)}-{f(hi)})" if len(agg["per_seed"]) > 1 else f(mean)


def _rows(res: dict[str, Any]):
    """(model, variant label, config, variant key) in table order: per model the shared
    configurations once, then every variant's configurations with learned depth."""
    for m in res["models"]:
        for c in res["shared_configs"]:
            yield m, "(any)", c, "base"
        for v, over in res["variants"].items():
            for c in res["configs"]:
                if c not in res["shared_configs"] or (
                        c != res["reference"] and sensor_variant(over)):
                    yield m, v, c, v


def table(res: dict[str, Any]) -> str:
    scenes = res["scenes"]
    size = "x".join(str(s) for s in res["size"][::-1]) if res["size"] else "-"
    spread = " (min-max over seeds)" if len(res["seeds"]) > 1 else ""
    lines = [f"# Truth table: {', '.join(scenes)}; seeds {', '.join(map(str, res['seeds']))}; "
             f"{res['frames']} frames at {size}", "",
             f"Mean over seeds{spread}. Variants: " + "; ".join(
                 f"`{v}` " + (" ".join(o) if o else "(the composed defaults)")
                 for v, o in res["variants"].items()) + ". Models: " + "; ".join(
                 f"`{m}` " + (s.get("path") or "simulated teacher (backend labels)")
                 for m, s in res["models"].items()) + f". L and L+S do not depend on the "
             f"model or on a variant of learned depth: one row each (a variant with "
             f"{', '.join(SENSOR_KEYS)} has its own L+S row). Labels: "
             + ("the world's (an oracle: `--labels truth`)" if res.get("labels") == "truth"
                else "from the model only (`label_source` model or none: the simulated "
                     "teacher has no head, so its floor-label and glass safeguards are "
                     "skipped)")
             + f". Wall time {res['wall_s']:.0f} s."]
    head = ["model", "variant", "config", *scenes]
    for key, title, pct in SCALARS:
        lines += ["", f"## {title}{' (%)' if pct else ''}", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for m, label, c, v in _rows(res):
            r = res["results"][m][v]
            lines.append("| " + " | ".join([m, label, c] + [_cell(r[sc][c], key, pct)
                                                            for sc in scenes]) + " |")
    cls = CLASS_KEYS[:-2]
    cause = CAUSES[1:-1]
    head = ["model", "variant", "config", "scene", "false", *SOURCES, *cls, *cause,
            "unrecorded"]
    lines += ["", "## False lethal cells per frame by source, class and cause (mean over "
                  "seeds)", "",
              "Source (lidar, tof, learned, persisted) sums to false. Class: the true class "
              "of the depth pixels that marked the cell (for a persisted cell, at its last "
              "marking); LiDAR-marked cells and unrecorded persisted cells have none. Cause: "
              "beyond_range, depth_edge, misplaced, hallucinated, moved (the cell was a true "
              "obstacle when last marked); LiDAR-marked cells have none. unrecorded: persisted "
              "cells marked before the record began.", "",
              "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m, label, c, v in _rows(res):
        for sc in scenes:
            mean = res["results"][m][v][sc][c]["mean"]
            row = [m, label, c, sc, _f(mean["false_cells"])]
            row += [_f(mean["false_by_source"][k]) for k in SOURCES]
            row += [_f(mean["false_by_class"][k]) for k in cls]
            row += [_f(mean["false_by_cause"][k]) for k in cause]
            row += [_f(mean["persisted_by_source"]["unrecorded"])]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _f(v: float | None) -> str:
    return "-" if v is None else (f"{v:.1f}" if abs(v) < 1000 else f"{v:.0f}")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    res = bench(args)
    res["argv"] = list(sys.argv[1:] if argv is None else argv)
    js, md = save(Path(args.out), "truth", res, table(res))
    t = res["timing"]
    print(f"\nwall time {res['wall_s']:.1f} s (rendering {t['render_s']:.1f} s, replays "
          f"{t['replay_s']:.1f} s); wrote {js}, {md}")
    return res


if __name__ == "__main__":
    main()
