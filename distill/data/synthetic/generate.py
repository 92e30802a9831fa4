"""``distill data synth``: render a synthetic frame store, with its statistics.

Frames are rendered and written by a pool of worker processes (each frame is a pure
function of config, seed, sequence and index, so the result does not depend on the number
of workers). Every ``sequence_length`` frames a new scene instance and trajectory start a
new sequence. The statistics (``stats.json`` and a printed table) are what the issue asks
to calibrate against the paper: ToF invalid fraction (d = 0 or d > 5 m) mean/std and per
class, its causes, the confidence histogram, LiDAR returns per class, the simulated
teacher's error and where the hybrid target comes from.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import logging
import math
import os
import shutil
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from distill.core.classes import CLASSES
from distill.core.errors import InputError
from distill.data.depth import TOF_MAX_RANGE, invalid_mask
from distill.data.framestore import (
    Frame,
    FrameRef,
    FrameStoreError,
    FrameStoreWriter,
    StoreMeta,
)
from distill.data.hybrid import HybridConfig, align_teacher, build_target
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.occupancy import static_map
from distill.data.synthetic.tof import REASON_NAMES, reason_counts
from distill.data.synthetic.world import SyntheticWorld, WorldConfig, world_config
from distill.data.true_occupancy import DYNAMIC_HEADER

log = logging.getLogger(__name__)

SYNTH_MODALITIES = ("rgb", "tof", "conf", "gt", "teacher", "seg", "scan")
EXTRA_MODALITIES = ("normal", "material")
CONF_BINS = np.linspace(0.0, 1.0, 11)
MAX_TRUTH = 10.0  # metres: truth beyond this is not used to score the teacher


@dataclass
class SynthJob:
    out: Path
    frames: int
    sequence_length: int = 300
    seed: int = 0
    val_fraction: float = 0.1
    workers: int = 2
    overwrite: bool = False
    rgb_ext: str = ".png"
    extra_modalities: tuple[str, ...] = ()  # "normal", "material": also write these truths
    world: WorldConfig = field(default_factory=WorldConfig)
    hybrid: HybridConfig = field(default_factory=HybridConfig)


def sequence_names(job: SynthJob) -> list[tuple[str, int]]:
    """(name, number of frames) per sequence."""
    n = max(1, math.ceil(job.frames / job.sequence_length))
    sizes = [job.sequence_length] * (n - 1) + [job.frames - job.sequence_length * (n - 1)]
    return [(f"{job.world.scene}_{k:03d}", s) for k, s in enumerate(sizes)]


def splits(seqs: list[tuple[str, int]], val_fraction: float) -> dict[str, list[str]]:
    """Hold out whole sequences when there are several, else the tail of the one sequence."""
    if val_fraction <= 0:
        return {"train": [s for s, _ in seqs]}
    if len(seqs) >= 2:
        n_val = min(len(seqs) - 1, max(1, round(len(seqs) * val_fraction)))
        return {"train": [s for s, _ in seqs[:-n_val]], "val": [s for s, _ in seqs[-n_val:]]}
    name, n = seqs[0]
    if n < 2:
        return {"train": [name]}
    cut = min(n - 1, max(1, int(round(n * (1 - val_fraction)))))
    return {"train": [f"{name}[0:{cut}]"], "val": [f"{name}[{cut}:]"]}


def store_meta(job: SynthJob, world: SyntheticWorld, seqs: list[tuple[str, int]]) -> StoreMeta:
    return StoreMeta(
        name=job.world.scene, camera=world.camera, T_base_camera=world.T_base_camera,
        lidar=world.lidar, modalities=SYNTH_MODALITIES + tuple(job.extra_modalities),
        rgb_ext=job.rgb_ext,
        teacher_kind=job.world.teacher.kind, teacher_name="simulated_teacher",
        splits=splits(seqs, job.val_fraction), sequences=[s for s, _ in seqs],
        fps=job.world.fps, source=f"synthetic world, scene {job.world.scene}, seed {job.seed}",
        extra={"generator": "distill data synth", "band": list(job.world.band),
               "config_hash": job_hash(job),
               "materials": [m.name for m in TABLE.materials]})


# --------------------------------------------------------------------------- per frame


def frame_stats(fr, kind: str, hybrid: HybridConfig) -> dict[str, Any]:
    """Statistics of one rendered frame (summed/averaged over frames by :func:`summarise`).

    The teacher alignment and target shares come from :func:`build_target`, the same code
    the training dataset runs, so ``stats.json`` describes what the student is trained on.
    """
    d, conf, seg = fr.tof.depth, fr.tof.conf, fr.seg
    invalid = invalid_mask(d, TOF_MAX_RANGE)
    per_class = np.bincount(seg.ravel(), minlength=256)[:len(CLASSES)]
    per_class_inv = np.bincount(seg[invalid].ravel(), minlength=256)[:len(CLASSES)]
    truth_ok = (fr.gt > 0) & (fr.gt <= MAX_TRUTH)
    out: dict[str, Any] = {
        "invalid": float(invalid.mean()),
        "class_pixels": per_class.tolist(), "class_invalid": per_class_inv.tolist(),
        "reasons": reason_counts(fr.tof.reason),
        "conf_hist": np.histogram(conf, CONF_BINS)[0].tolist(),
        "scan_class": np.bincount(fr.scan_class, minlength=256)[[*range(len(CLASSES)), 255]]
        .tolist(),
    }
    gt_fit = align_teacher(fr.teacher, kind, fr.gt, truth_ok, cfg=HybridConfig(
        min_valid_fraction=0.0, d_max=MAX_TRUTH, d_max_teacher=MAX_TRUTH))
    out["teacher_abs_rel_gt"] = _abs_rel(gt_fit.metric, fr.gt, truth_ok)
    frame = Frame(ref=FrameRef("synth", fr.index), stamp_ns=fr.stamp_ns, pose=fr.pose,
                  rgb=fr.rgb, tof=d, conf=conf, gt=fr.gt, teacher=fr.teacher, seg=seg)
    target, align = build_target(frame, kind, hybrid)
    out["teacher_abs_rel_tof"] = _abs_rel(align.metric, fr.gt, truth_ok) if align.ok else None
    out["teacher_fallback"] = not align.ok
    out["source"] = np.bincount(target.source.ravel(), minlength=3)[:3].tolist()
    return out


def _abs_rel(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float | None:
    m = mask & (pred > 0)
    if not m.any():
        return None
    return float(np.mean(np.abs(pred[m] - gt[m]) / gt[m]))


# --------------------------------------------------------------------------- workers

_WORLDS: dict[tuple[str, int], SyntheticWorld] = {}


def _world(job: SynthJob, seq_index: int) -> SyntheticWorld:
    """The scene instance of a sequence, kept while a worker renders its chunks."""
    key = (job_hash(job), seq_index)
    if key not in _WORLDS:
        _WORLDS.clear()
        _WORLDS[key] = SyntheticWorld(job.world, job.seed, seq_index)
    return _WORLDS[key]


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _single_threaded_children():
    """Worker processes use one thread each: N workers on N cores, no oversubscription
    by BLAS or OpenCV thread pools (set before spawning, restored after)."""
    old = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init_worker() -> None:
    import cv2

    cv2.setNumThreads(1)


def render_chunk(job: SynthJob, meta: StoreMeta, seq: str, seq_index: int,
                 indices: list[int]) -> dict[str, Any]:
    """Render and write frames; returns their index rows, stats, moving objects, timings."""
    world = _world(job, seq_index)
    writer = FrameStoreWriter(job.out, meta, overwrite=True)
    rows, stats, dynamic = [], [], []
    t_render = t_write = t_cast = t_stats = 0.0
    for i in indices:
        t0 = time.perf_counter()
        fr = world.frame(i)
        t1 = time.perf_counter()
        extra = {m: getattr(fr, m) for m in job.extra_modalities}
        info = writer.write_files(seq, i, fr.stamp_ns, fr.pose, rgb=fr.rgb, tof=fr.tof.depth,
                                  conf=fr.tof.conf, gt=fr.gt, teacher=fr.teacher, seg=fr.seg,
                                  scan=fr.scan, **extra)
        t2 = time.perf_counter()
        t_render += t1 - t0
        t_write += t2 - t1
        t_cast += world.last_cast_s
        rows.append(info)
        stats.append(frame_stats(fr, job.world.teacher.kind, job.hybrid))
        t_stats += time.perf_counter() - t2
        for obj, cls, c in fr.moving:
            dynamic.append([i, obj, cls, *(round(float(v), 4) for v in c)])
    return {"seq": seq, "rows": rows, "stats": stats, "dynamic": dynamic,
            "time": {"render": t_render, "cast": t_cast, "write": t_write, "stats": t_stats}}


# --------------------------------------------------------------------------- driver


def job_hash(job: SynthJob) -> str:
    """Fingerprint of everything that determines the rendered frames and statistics."""
    d = dataclasses.asdict(job)
    d.pop("out"), d.pop("workers"), d.pop("overwrite")
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def existing(job: SynthJob) -> dict[str, Any] | None:
    """Statistics of an up-to-date store at ``job.out`` (same config), None if there is none.

    A store rendered with a different config is an error unless ``overwrite`` is set, so
    a typo never silently replaces (or silently reuses) a data set.
    """
    meta_path = job.out / "dataset.yaml"
    if not meta_path.exists() or job.overwrite:
        return None
    try:
        old = (yaml.safe_load(meta_path.read_text()) or {}).get("extra", {}).get("config_hash")
    except yaml.YAMLError:
        old = None
    stats_path = job.out / "stats.json"
    if old != job_hash(job):
        raise FrameStoreError(f"{job.out}: a frame store with a different config exists "
                              f"(pass overwrite=true to replace it)")
    if not stats_path.is_file():
        raise FrameStoreError(f"{stats_path}: missing, so the store is incomplete "
                              f"(pass overwrite=true to render it again)")
    return json.loads(stats_path.read_text())


def _remove_old_store(root: Path) -> None:
    """Delete what an earlier frame store at ``root`` listed (and nothing else)."""
    meta_path = root / "dataset.yaml"
    if not meta_path.is_file():
        return
    old = yaml.safe_load(meta_path.read_text()) or {}
    for seq in old.get("sequences", []):
        if seq and "/" not in str(seq) and (root / str(seq)).is_dir():
            shutil.rmtree(root / str(seq))
    for name in ("dataset.yaml", "stats.json", "contact_sheet.png"):
        (root / name).unlink(missing_ok=True)


def generate(job: SynthJob, progress: bool = True) -> dict[str, Any]:
    """Write the frame store at ``job.out``; returns the statistics (also in stats.json).

    An existing store is replaced only with ``job.overwrite``; otherwise an up-to-date one
    is reused and any other is refused (:func:`existing`).
    """
    if job.frames < 1:
        raise InputError(f"frames must be >= 1, got {job.frames}")
    reuse = existing(job)
    if reuse is not None:
        return reuse
    seqs = sequence_names(job)
    world0 = SyntheticWorld(job.world, job.seed, 0)
    meta = store_meta(job, world0, seqs)
    _remove_old_store(job.out)
    writer = FrameStoreWriter(job.out, meta, overwrite=True)
    chunk = 16
    tasks = [(seq, k, list(range(s, min(s + chunk, n))))
             for k, (seq, n) in enumerate(seqs) for s in range(0, n, chunk)]
    results: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    bar = tqdm(total=job.frames, desc=f"synth {job.world.scene}", unit="frame",
               disable=not progress)
    if job.workers <= 1:
        for seq, k, idx in tasks:
            results.append(render_chunk(job, meta, seq, k, idx))
            bar.update(len(idx))
    else:
        with _single_threaded_children(), ProcessPoolExecutor(
                job.workers, mp_context=get_context("spawn"), initializer=_init_worker) as pool:
            futs = [pool.submit(render_chunk, job, meta, seq, k, idx) for seq, k, idx in tasks]
            for f in as_completed(futs):
                results.append(f.result())
                bar.update(len(results[-1]["rows"]))
    bar.close()
    wall = time.perf_counter() - t0
    dynamic: dict[str, list[list[Any]]] = {s: [] for s, _ in seqs}
    for r in results:
        for info in r["rows"]:
            writer.record(info, r["seq"])
        dynamic[r["seq"]] += r["dynamic"]
    for k, (seq, _) in enumerate(seqs):
        scene = world0.scene if k == 0 else SyntheticWorld(job.world, job.seed, k).scene
        writer.write_map(seq, static_map(scene, band=job.world.band))
        with (job.out / seq / "dynamic.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(DYNAMIC_HEADER)
            w.writerows(sorted(dynamic[seq], key=lambda row: (row[0], row[1])))
    writer.close()
    stats = summarise(job, [s for r in results for s in r["stats"]], results, wall)
    (job.out / "stats.json").write_text(json.dumps(stats, indent=2))
    return stats


def _mean_std(xs: list[float | None]) -> dict[str, float | int | None]:
    v = np.array([x for x in xs if x is not None], np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
            "max": float(v.max()), "n": int(v.size)}


def summarise(job: SynthJob, per_frame: list[dict[str, Any]], results: list[dict[str, Any]],
              wall: float) -> dict[str, Any]:
    px = np.sum([s["class_pixels"] for s in per_frame], 0)
    inv = np.sum([s["class_invalid"] for s in per_frame], 0)
    total = float(px.sum()) or 1.0
    reasons: Counter[str] = Counter()
    for s in per_frame:
        reasons.update(s["reasons"])
    n_pix = sum(reasons.values()) or 1
    hist = np.sum([s["conf_hist"] for s in per_frame], 0)
    scan = np.sum([s["scan_class"] for s in per_frame], 0)
    src = np.sum([s["source"] for s in per_frame], 0)
    times = {k: sum(r["time"][k] for r in results)
             for k in ("render", "cast", "write", "stats")}
    busy = (times["render"] + times["write"] + times["stats"]) or 1.0
    return {
        "scene": job.world.scene, "frames": len(per_frame),
        "sequences": len(sequence_names(job)), "seed": job.seed,
        "tof_invalid_fraction": _mean_std([s["invalid"] for s in per_frame]),
        "tof_invalid_by_class": {
            c: {"pixel_share": float(px[i] / total),
                "invalid_fraction": float(inv[i] / px[i]) if px[i] else None}
            for i, c in enumerate(CLASSES)},
        "tof_invalid_causes": {name: reasons[name] / n_pix for name in REASON_NAMES},
        "confidence_histogram": {"bin_edges": CONF_BINS.round(2).tolist(),
                                 "fraction": (hist / max(hist.sum(), 1)).tolist()},
        "lidar": {"no_return_fraction": float(scan[-1] / max(scan.sum(), 1)),
                  "class_share": {c: float(scan[i] / max(scan.sum(), 1))
                                  for i, c in enumerate(CLASSES)}},
        "teacher": {
            "kind": job.world.teacher.kind, "name": "simulated_teacher",
            "abs_rel_truth_aligned": _mean_std([s["teacher_abs_rel_gt"] for s in per_frame]),
            "abs_rel_tof_aligned": _mean_std([s["teacher_abs_rel_tof"] for s in per_frame]),
            "tof_alignment_fallbacks": int(sum(s["teacher_fallback"] for s in per_frame))},
        "target_source": {k: float(src[i] / max(src.sum(), 1))
                          for i, k in enumerate(("none", "tof", "teacher"))},
        "timing": {"wall_s": wall, "frames_per_s": len(per_frame) / wall if wall else None,
                   "workers": job.workers,
                   "share": {"ray_casting": times["cast"] / busy,
                             "sensors_and_shading": (times["render"] - times["cast"]) / busy,
                             "encode_and_write": times["write"] / busy,
                             "statistics": times["stats"] / busy}},
    }


def format_stats(stats: dict[str, Any]) -> str:
    """The human-readable table printed by ``distill data synth``."""
    inv = stats["tof_invalid_fraction"]
    lines = [f"scene {stats['scene']}: {stats['frames']} frames in {stats['sequences']} "
             f"sequence(s), seed {stats['seed']}",
             f"ToF invalid fraction (d = 0 or d > 5 m): mean {inv['mean']:.1%}  "
             f"std {inv['std']:.1%}  min {inv['min']:.1%}  max {inv['max']:.1%}", "",
             f"{'class':<10}{'pixels':>9}{'ToF invalid':>13}{'LiDAR beams':>13}"]
    for c in CLASSES:
        row = stats["tof_invalid_by_class"][c]
        f = row["invalid_fraction"]
        lines.append(f"{c:<10}{row['pixel_share']:>9.1%}"
                     f"{'-' if f is None else format(f, '.1%'):>13}"
                     f"{stats['lidar']['class_share'][c]:>13.1%}")
    lines.append(f"{'no return':<10}{'':>9}{'':>13}{stats['lidar']['no_return_fraction']:>13.1%}")
    lines += ["", "ToF invalid causes (share of all pixels): " + ", ".join(
        f"{k} {v:.1%}" for k, v in stats["tof_invalid_causes"].items() if k != "valid" and v)]
    h = stats["confidence_histogram"]
    lines.append("confidence histogram (10 bins 0..1): " + " ".join(
        f"{v:.2f}" for v in h["fraction"]))
    t = stats["teacher"]
    a, b = t["abs_rel_truth_aligned"], t["abs_rel_tof_aligned"]
    lines.append(f"simulated teacher ({t['kind']}): AbsRel aligned to truth "
                 f"{_fmt(a['mean'])} +- {_fmt(a['std'])}; aligned with the ToF's valid pixels "
                 f"{_fmt(b['mean'])} +- {_fmt(b['std'])} ({t['tof_alignment_fallbacks']} "
                 f"fallbacks)")
    s = stats["target_source"]
    lines.append(f"hybrid target: ToF {s['tof']:.1%}, teacher {s['teacher']:.1%}, "
                 f"none {s['none']:.1%}")
    tm = stats["timing"]
    lines.append(f"{tm['frames_per_s']:.1f} frames/s with {tm['workers']} worker(s); time share: "
                 + ", ".join(f"{k} {v:.0%}" for k, v in tm["share"].items()))
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def job_from_config(cfg: Any) -> SynthJob:
    if cfg.get("out") in (None, "", "???"):
        raise InputError("out: give the output folder, e.g. out=data/synthetic/corridor")
    workers = int(cfg.get("workers", 2))
    if workers < 0:
        workers = os.cpu_count() or 1
    ext = str(cfg.get("rgb_format", "png")).lower().lstrip(".")
    if ext not in ("png", "jpg"):
        raise InputError(f"rgb_format: expected png or jpg, got {ext!r}")
    from distill.config import to_dataclass

    extra = tuple(cfg.get("extra_modalities") or ())
    unknown = sorted(set(extra) - set(EXTRA_MODALITIES))
    if unknown:
        raise InputError(f"extra_modalities: {unknown} unknown; choose from "
                         f"{list(EXTRA_MODALITIES)}")
    return SynthJob(out=Path(str(cfg.out)), frames=int(cfg.frames),
                    sequence_length=int(cfg.get("sequence_length", 300)),
                    seed=int(cfg.get("seed", 0)), val_fraction=float(cfg.get("val_fraction", 0.1)),
                    workers=workers, overwrite=bool(cfg.get("overwrite", False)),
                    rgb_ext=f".{ext}", extra_modalities=extra, world=world_config(cfg),
                    hybrid=to_dataclass(HybridConfig, cfg.get("hybrid"), "hybrid"))


def run(cfg: Any) -> int:
    job = job_from_config(cfg)
    if existing(job) is not None:
        log.info(f"{job.out} is up to date (same config and seed): reusing it")
    stats = generate(job, progress=True)
    print(format_stats(stats))
    print(f"\nwrote {job.out} (stats in {job.out / 'stats.json'})")
    return 0
