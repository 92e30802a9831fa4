"""``distill eval``: measure a predictor on a frame-store split and write the results.

The truth of a frame is its true depth (``gt``) when the store has it, else (``truth=auto``)
the valid ToF pixels (confidence >= tau, d_min < d < d_max: what a real recording such as
the Femto Bolt corridor offers). Metrics (:mod:`distill.core.metrics`) are computed per image
and averaged; images without a valid truth pixel are skipped and counted. Range bands (the
0.3-1.0 m near range by default) restrict the truth to ``[lo, hi)`` metres.

Outputs in ``out``: ``metrics.json`` (stable keys, below), ``metrics.md`` (a table),
TensorBoard scalars under ``tb/`` and ``worst_frames.png`` (RGB, truth, prediction and
absolute error of the frames with the largest RMSE).

``metrics.json``::

    {"source": {...}, "data": {"paths": [...], "split": ...}, "frames": N,
     "truth": {"gt": n, "tof": n, "none": n},
     "depth": {abs_rel, sq_rel, rmse, rmse_log, log10, silog, mae, delta1..3, images, skipped},
     "bands": {"0.3-1.0": {... the same keys ...}},
     "regions": {"floor": {... the same keys ...}, "tof_holes": {...}},
     "seg": {"miou", "iou": {class: value}, "pixel_acc"} | null,
     "worst": [{"id", "rmse", "abs_rel"}], "config": {...},
     "run": {"processes", "seconds", "frames_per_s"}}

Under ``torchrun --nproc_per_node N -m distill eval ...`` each rank evaluates every N-th
batch and rank 0 writes the outputs; everything but ``run`` equals one process's, exactly.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from distill.config import ConfigError, to_dataclass
from distill.core.classes import FLOOR
from distill.core.metrics import (
    ALIGNMENTS,
    DEPTH_KEYS,
    DepthMetrics,
    SegMetrics,
    align,
)
from distill.data.colorize import colorize_depth
from distill.data.dataset import DatasetConfig, FrameDataset, denormalize_image
from distill.data.distributed import (
    DistInfo,
    all_reduce_sum,
    barrier,
    cleanup,
    gather_objects,
    rank_device,
    setup,
)
from distill.data.hybrid import HybridConfig, tof_valid_mask
from distill.data.shard import Shard, ShareProgress, resolve_shard
from distill.eval.predictors import Prediction, Predictor

TRUTHS = ("auto", "gt", "tof")
# pixel subsets where the costmap is decided: the floor (its true label; a floor point that
# comes out short rises into the height band) and the ToF holes (the pixels the runtime
# fills with learned depth: confidence < tau or out of range)
REGIONS = ("floor", "tof_holes")
EIGEN_CROP = (45, 471, 41, 601)  # rows, cols of the Eigen crop on NYU's 480 x 640 frames


@dataclass
class EvalConfig:
    """``conf/eval.yaml`` ``metrics`` section."""

    min_depth: float = 1e-3
    max_depth: float = 10.0
    alignment: str = "none"          # none | median | lsq, per image
    truth: str = "auto"              # auto (gt, else valid ToF) | gt | tof
    eigen_crop: bool = False
    bands: list[list[float]] = field(default_factory=lambda: [[0.3, 1.0]])
    # region name -> band [lo, hi) m: metrics on that pixel subset within the band
    regions: dict[str, list[float]] = field(default_factory=dict)
    worst_k: int = 4                 # frames in worst_frames.png (0: no picture)
    max_frames: int | None = None    # evaluate the first N frames only

    def __post_init__(self) -> None:
        if self.alignment not in ALIGNMENTS:
            raise ConfigError(f"metrics.alignment: expected one of {ALIGNMENTS}, "
                              f"got {self.alignment!r}")
        if self.truth not in TRUTHS:
            raise ConfigError(f"metrics.truth: expected one of {TRUTHS}, got {self.truth!r}")
        if not 0 <= self.min_depth < self.max_depth:
            raise ConfigError(f"metrics: need 0 <= min_depth < max_depth, got "
                              f"{self.min_depth}, {self.max_depth}")
        bands = []
        for b in self.bands or []:
            if len(b) != 2 or not 0 <= float(b[0]) < float(b[1]):
                raise ConfigError(f"metrics.bands: each band is [lo, hi) metres with "
                                  f"0 <= lo < hi, got {b!r}")
            bands.append([float(b[0]), float(b[1])])
        self.bands = bands
        regions = {}
        for name, b in dict(self.regions or {}).items():
            if name not in REGIONS:
                raise ConfigError(f"metrics.regions: {name!r} is not one of {list(REGIONS)}")
            if b is None or len(b) != 2 or not 0 <= float(b[0]) < float(b[1]):
                raise ConfigError(f"metrics.regions.{name}: expected a band [lo, hi) metres "
                                  f"with 0 <= lo < hi, got {b!r}")
            regions[str(name)] = [float(b[0]), float(b[1])]
        self.regions = regions


def band_name(band: list[float] | tuple[float, float]) -> str:
    """``[0.3, 1.0]`` -> ``"0.3-1.0"`` (the key in metrics.json)."""
    def num(v: float) -> str:
        text = f"{float(v):.3f}".rstrip("0")
        return text + "0" if text.endswith(".") else text
    return f"{num(band[0])}-{num(band[1])}"


def eigen_mask(h: int, w: int) -> np.ndarray:
    """The Eigen crop scaled to an (h, w) image."""
    r0, r1, c0, c1 = EIGEN_CROP
    m = np.zeros((h, w), bool)
    m[round(r0 * h / 480):round(r1 * h / 480), round(c0 * w / 640):round(c1 * w / 640)] = True
    return m


def eval_dataset(data_cfg: Any, split: str | None, size: tuple[int, int] | None
                 ) -> tuple[Dataset, list[str]]:
    """Every frame of ``split`` of the configured store(s), once, without augmentation.

    A mix is evaluated as the concatenation of its stores (not sampled by weight).
    """
    dc = to_dataclass(DatasetConfig, data_cfg, "dataset")
    hyb = to_dataclass(HybridConfig, dc.hybrid, "dataset.hybrid")
    size = size if size is not None else (tuple(dc.size) if dc.size is not None else None)
    paths = [m["path"] for m in dc.mix] if dc.mix else [dc.path]
    if not all(paths):
        raise ConfigError("dataset.path: set it to a frame store folder (data=...)")
    parts = [FrameDataset(Path(p), split=split, size=size, hybrid=hyb, on_error=dc.on_error,
                          teacher_kind=dc.teacher_kind, lookback=dc.lookback) for p in paths]
    return (parts[0] if len(parts) == 1 else ConcatDataset(parts)), [str(p) for p in paths]


def _truth(batch: dict[str, Any], i: int, cfg: EvalConfig, hyb: HybridConfig
           ) -> tuple[np.ndarray, str]:
    """(truth depth (H, W), its source) of item i; zeros and 'none' when there is none."""
    gt = batch["gt"][i, 0].numpy()
    if cfg.truth in ("auto", "gt") and bool(batch["has_gt"][i]):
        return gt, "gt"
    if cfg.truth in ("auto", "tof") and bool(batch["has_tof"][i]):
        tof, conf = batch["tof"][i, 0].numpy(), batch["conf"][i, 0].numpy()
        valid = tof_valid_mask(tof, conf, hyb.tau, hyb.d_min, hyb.d_max)
        return np.where(valid, tof, 0.0).astype(np.float32), "tof"
    return np.zeros_like(gt), "none"


def region_mask(batch: dict[str, Any], i: int, name: str, hyb: HybridConfig) -> np.ndarray:
    """The pixels of item i that belong to region ``name`` (see :data:`REGIONS`)."""
    if name == "floor":
        return batch["seg"][i].numpy() == FLOOR
    tof, conf = batch["tof"][i, 0].numpy(), batch["conf"][i, 0].numpy()
    if not bool(batch["has_tof"][i]):
        return np.ones(tof.shape, bool)
    return ~tof_valid_mask(tof, conf, hyb.tau, hyb.d_min, hyb.d_max)


WORST_MIN_GAP = 15   # frames of one sequence apart, so the worst frames are not one moment
# worst_frames.png's layout: the column headers, a row's caption, the colour bars (pixels)
WORST_HEADER, WORST_CAPTION, WORST_BARS = 22, 18, 30


def _put(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.4) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), 1,
                cv2.LINE_AA)


def _colour_bar(width: int, vmax: float, unit: str) -> np.ndarray:
    """A turbo bar 0..vmax under a tile, with its end and middle values."""
    bar = np.zeros((WORST_BARS, width, 3), np.uint8)
    ramp = np.linspace(1e-6, vmax, max(width - 16, 2), dtype=np.float32)[None].repeat(8, 0)
    bar[2:10, 8:8 + ramp.shape[1]] = colorize_depth(ramp, vmax)
    ticks = ((0.0, 8), (0.5, width // 2 - 10), (1.0, width - 40)) if width >= 160 else \
        ((0.0, 4), (1.0, width - 34))   # a narrow tile: its ends only
    for frac, anchor in ticks:
        _put(bar, f"{frac * vmax:g} {unit}", (anchor, 24), 0.35 if width >= 160 else 0.3)
    return bar


def worst_frames_png(path: Path, worst: list[dict[str, Any]], max_depth: float) -> None:
    """The worst frames, one row each: RGB | truth | prediction | absolute error, with
    column headers, each row's caption above it (not on the image) and colour bars for the
    depth (0..max_depth m) and the error (0..1 m)."""
    if not worst:
        return
    th, tw = worst[0]["rgb"].shape[:2]
    wide = tw >= 240
    heads = ["RGB", "truth (m; magenta: none)", "prediction, aligned (m)", "|error| (m)"] \
        if wide else ["RGB", "truth", "prediction", "|error|"]
    header = np.zeros((WORST_HEADER, 4 * tw, 3), np.uint8)
    for j, name in enumerate(heads):
        _put(header, name, (j * tw + 4, 15), 0.45 if wide else 0.35)
    parts = [header]
    for w in worst:
        err = np.where(w["truth"] > 0, np.abs(w["pred"] - w["truth"]), 0.0)
        tiles = [w["rgb"], colorize_depth(w["truth"], max_depth),
                 colorize_depth(w["pred"], max_depth),
                 colorize_depth(np.where(w["truth"] > 0, err + 1e-6, 0.0), 1.0)]
        caption = np.zeros((WORST_CAPTION, 4 * tw, 3), np.uint8)
        _put(caption, f"{w['id']}   rmse {w['rmse']:.3f} m", (6, 13), 0.4 if wide else 0.33)
        parts += [caption, np.concatenate(tiles, 1)]
    blank = np.zeros((WORST_BARS, tw, 3), np.uint8)
    parts.append(np.concatenate([blank, _colour_bar(tw, max_depth, "m"),
                                 _colour_bar(tw, max_depth, "m"), _colour_bar(tw, 1.0, "m")],
                                1))
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(parts, 0), cv2.COLOR_RGB2BGR))


def _keep_worst(worst: list[dict[str, Any]], new: dict[str, Any], k: int
                ) -> list[dict[str, Any]]:
    """The ``k`` worst frames by RMSE, at most one per ``WORST_MIN_GAP`` frames of a
    sequence: a neighbour of a worse frame is a near-duplicate, not another example."""
    seq, _, idx = str(new["id"]).rpartition("/")

    def near(w: dict[str, Any]) -> bool:
        s, _, i = str(w["id"]).rpartition("/")
        return s == seq and idx.isdigit() and i.isdigit() and \
            abs(int(i) - int(idx)) < WORST_MIN_GAP

    close = [w for w in worst if near(w)]
    if any(w["rmse"] >= new["rmse"] for w in close):
        return worst
    kept = [w for w in worst if not near(w)] + [new]
    return sorted(kept, key=lambda w: -w["rmse"])[:k]


def evaluate(predictor: Predictor, dataset: Dataset, cfg: EvalConfig | None = None,
             hybrid: HybridConfig | None = None, batch_size: int = 8, num_workers: int = 0,
             progress: bool = True, shard: Shard | None = None, info: DistInfo | None = None,
             progress_dir: Path | None = None) -> dict[str, Any]:
    """Run ``predictor`` over ``dataset`` and return the ``metrics.json`` dict (without the
    ``source``/``data`` fields, which :func:`write_outputs`'s callers add).

    Under ``torchrun`` (``info``) each rank predicts its ``shard`` of the batches; every
    frame's metrics come back to all ranks and are added in frame order, so the result is
    the one-process result exactly (``progress_dir`` holds the ranks' progress counts)."""
    cfg = cfg or EvalConfig()
    hyb = hybrid or HybridConfig()
    shard, info = shard or Shard(), info or DistInfo()
    n = len(dataset) if cfg.max_frames is None else min(len(dataset), cfg.max_frames)
    mine = shard.batches(list(range(n)), batch_size)
    loader = DataLoader(torch.utils.data.Subset(dataset, range(n)), batch_sampler=mine,
                        num_workers=num_workers)
    whole, bands, regions = _depth_metrics(cfg)
    seg = SegMetrics()
    seg_seen = False
    rows: list[tuple[int, str, str, Any, dict, dict]] = []   # per frame, see _add_rows
    worst: list[dict[str, Any]] = []
    crop = None
    bad_frames = 0   # items replaced because their frame was bad (dataset.on_error=skip)
    bar = ShareProgress(progress_dir or Path("."), shard, info, sum(len(b) for b in mine),
                        f"eval {getattr(predictor, 'name', '')}", progress)
    for positions, batch in zip(mine, loader, strict=True):
        if "n_skipped" in batch:   # summed from the batches: exact with loader workers too
            bad_frames += int(torch.as_tensor(batch["n_skipped"]).sum())
        pred, depth, hw = _predict(predictor, batch)
        if cfg.eigen_crop and crop is None:
            crop = eigen_mask(*hw)
        for i in range(depth.shape[0]):
            truth, src = _truth(batch, i, cfg, hyb)
            p, fid = depth[i, 0], str(batch["id"][i])
            r = whole.row(p, truth, crop)
            rows.append((positions[i], fid, src, r,
                         {k: m.row(p, truth, crop) for k, m in bands.items()},
                         {name: m.row(p, truth, region_mask(batch, i, name, hyb)
                                       if crop is None else
                                       region_mask(batch, i, name, hyb) & crop)
                          for name, m in regions.items()}))
            if r is not None and cfg.worst_k > 0 and not info.enabled:
                worst = _keep_worst(worst, {"id": fid, "rmse": r["rmse"],   # if among them
                                            **_picture(batch, i, p, truth, whole, crop, cfg)},
                                    cfg.worst_k)
        if pred.seg is not None:
            labels = batch["seg"]
            if bool((labels != 255).any()):
                seg_seen = True
                s = pred.seg
                s = torch.from_numpy(s).argmax(1) if s.ndim == 4 else torch.from_numpy(s)
                if tuple(s.shape[-2:]) != hw:
                    s = torch.nn.functional.interpolate(s[:, None].float(), size=hw,
                                                        mode="nearest")[:, 0].long()
                seg.update(s, labels)
        bar.update(len(positions))
    bar.wait()
    barrier(info)
    bar.close()
    if info.enabled:   # every rank's frames, to every rank
        rows = sorted((r for part in gather_objects(rows, info) for r in part),
                      key=lambda r: r[0])
        worst = _worst_over_ranks(rows, predictor, dataset, mine, cfg, hyb, whole, info)
        seg.load_state(all_reduce_sum(seg.state(), info))
        seen, bad = all_reduce_sum(np.array([float(seg_seen), bad_frames]), info)
        seg_seen, bad_frames = seen > 0, int(round(bad))
    truth_counts, per_frame = _add_rows(sorted(rows, key=lambda r: r[0]), whole, bands,
                                        regions)
    per_frame.sort(key=lambda r: -r["rmse"])
    result = {
        "frames": n,
        "bad_frames_skipped": bad_frames,
        "truth": truth_counts,
        "depth": whole.compute(),
        "bands": {k: m.compute() for k, m in bands.items()},
        "regions": {k: {"band": cfg.regions[k], **m.compute()} for k, m in regions.items()},
        "seg": seg.compute() if seg_seen else None,
        "worst": per_frame[:max(cfg.worst_k, 0)],
        "config": asdict(cfg),
    }
    result["_worst_images"] = worst
    return result


def _predict(predictor: Predictor, batch: dict[str, Any]
             ) -> tuple[Prediction, np.ndarray, tuple[int, int]]:
    """The batch's prediction, its depth (B, 1, H, W) at the images' size, and that size."""
    pred: Prediction = predictor.predict(batch)
    depth = np.asarray(pred.depth, np.float32)
    hw = tuple(batch["image"].shape[-2:])
    if depth.shape[-2:] != hw:
        depth = np.stack([cv2.resize(d[0], (hw[1], hw[0]), interpolation=cv2.INTER_LINEAR)
                          for d in depth])[:, None]
    return pred, depth, hw


def _picture(batch: dict[str, Any], i: int, p: np.ndarray, truth: np.ndarray,
             whole: DepthMetrics, crop: np.ndarray | None, cfg: EvalConfig
             ) -> dict[str, np.ndarray]:
    """Item i's row of worst_frames.png: RGB, the truth where valid, the aligned prediction."""
    valid = whole.valid_mask(truth) & (crop if crop is not None else True)
    return {"rgb": denormalize_image(batch["image"][i]), "truth": np.where(valid, truth, 0.0),
            "pred": align(p, truth, valid & (p > 0), cfg.alignment)}


def _worst_over_ranks(rows: list[tuple], predictor: Predictor, dataset: Dataset,
                      mine: list[list[int]], cfg: EvalConfig, hyb: HybridConfig,
                      whole: DepthMetrics, info: DistInfo) -> list[dict[str, Any]]:
    """The worst frames as one process picks them (the rule over every frame's RMSE, in
    frame order), their pictures made by the ranks that hold them: each predicts again the
    batches of its share that hold one, on a copy of the predictor, so its counts stay
    those of the pass."""
    worst: list[dict[str, Any]] = []
    for pos, fid, _, r, *_ in rows:
        if r is not None and cfg.worst_k > 0:
            worst = _keep_worst(worst, {"id": fid, "position": pos, "rmse": r["rmse"]},
                                cfg.worst_k)
    wanted = {w["position"] for w in worst}
    batches = [b for b in mine if wanted & set(b)]
    probe = copy.copy(predictor)
    pictures: dict[int, dict[str, np.ndarray]] = {}
    if batches:
        for positions, batch in zip(batches, DataLoader(dataset, batch_sampler=batches),
                                    strict=True):
            _, depth, hw = _predict(probe, batch)
            crop = eigen_mask(*hw) if cfg.eigen_crop else None
            for i, pos in enumerate(positions):
                if pos in wanted:
                    truth, _ = _truth(batch, i, cfg, hyb)
                    pictures[pos] = _picture(batch, i, depth[i, 0], truth, whole, crop, cfg)
    for part in gather_objects(pictures, info):
        pictures.update(part)
    return [{**w, **pictures[w["position"]]} for w in worst]


def _depth_metrics(cfg: EvalConfig) -> tuple[DepthMetrics, dict[str, DepthMetrics],
                                             dict[str, DepthMetrics]]:
    """The whole image's, the range bands' and the regions' metrics, empty."""
    whole = DepthMetrics(cfg.min_depth, cfg.max_depth, cfg.alignment)
    bands = {band_name(b): DepthMetrics(cfg.min_depth, cfg.max_depth, cfg.alignment,
                                        band=tuple(b)) for b in cfg.bands}
    regions = {name: DepthMetrics(cfg.min_depth, cfg.max_depth, cfg.alignment, band=tuple(b))
               for name, b in cfg.regions.items()}
    return whole, bands, regions


def _add_rows(rows: list[tuple], whole: DepthMetrics, bands: dict[str, DepthMetrics],
              regions: dict[str, DepthMetrics]) -> tuple[dict[str, int], list[dict]]:
    """Add the frames' rows (position, id, truth source, whole-image row, band rows, region
    rows), in the order given; returns the truth sources' counts and the per-frame RMSEs."""
    truth_counts = {"gt": 0, "tof": 0, "none": 0}
    per_frame = []
    for _, fid, src, r, band_rows, region_rows in rows:
        truth_counts[src] += 1
        whole.add(r)
        for k, m in bands.items():
            m.add(band_rows[k])
        for k, m in regions.items():
            m.add(region_rows[k])
        if r is not None:
            per_frame.append({"id": fid, "rmse": r["rmse"], "abs_rel": r["abs_rel"]})
    return truth_counts, per_frame


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{100 * v:.1f}%" if pct else f"{v:.3f}"


def markdown(result: dict[str, Any], title: str) -> str:
    """A person's view of one ``metrics.json``."""
    d = result["depth"]
    lines = [f"# {title}", "",
             f"{result['frames']} frames; truth: {result['truth']['gt']} true depth, "
             f"{result['truth']['tof']} valid ToF, {result['truth']['none']} none; "
             f"{d['skipped']} without a valid truth pixel; "
             f"{result.get('bad_frames_skipped', 0)} bad frames skipped (dataset.on_error=skip); "
             f"alignment {result['config']['alignment']}", "",
             "| " + " | ".join(DEPTH_KEYS) + " |", "|" + "---|" * len(DEPTH_KEYS),
             "| " + " | ".join(_fmt(d[k]) for k in DEPTH_KEYS) + " |", ""]
    rows = [(name, b) for name, b in result["bands"].items()]
    rows += [(f"{name}, {band_name(r['band'])}", r)
             for name, r in result.get("regions", {}).items()]
    if rows:
        lines += ["| band (m) / pixels | RMSE | MAE | AbsRel | delta1 | within 10 % | images |",
                  "|---|---|---|---|---|---|---|"]
        for name, b in rows:
            lines.append(f"| {name} | {_fmt(b['rmse'])} | {_fmt(b['mae'])} | "
                         f"{_fmt(b['abs_rel'])} | {_fmt(b['delta1'], True)} | "
                         f"{_fmt(b['rel10'], True)} | {b['images']} |")
        lines.append("")
    s = result["seg"]
    if s is not None:
        lines += ["| mIoU | " + " | ".join(s["iou"]) + " |",
                  "|---|" + "---|" * len(s["iou"]),
                  f"| {_fmt(s['miou'], True)} | "
                  + " | ".join(_fmt(v, True) for v in s["iou"].values()) + " |", ""]
    return "\n".join(lines)


def write_outputs(result: dict[str, Any], out: Path, title: str, step: int = 0) -> None:
    """metrics.json, metrics.md, TensorBoard scalars and worst_frames.png in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    worst = result.pop("_worst_images", [])
    (out / "metrics.json").write_text(json.dumps(result, indent=2, default=str))
    (out / "metrics.md").write_text(markdown(result, title) + "\n")
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(out / "tb")) as tb:
        for k in DEPTH_KEYS:
            if result["depth"][k] is not None:
                tb.add_scalar(f"eval/{k}", result["depth"][k], step)
        for name, b in result["bands"].items():
            for k in ("rmse", "mae", "abs_rel", "delta1", "rel10"):
                if b[k] is not None:
                    tb.add_scalar(f"eval/band_{name}/{k}", b[k], step)
        for name, b in result.get("regions", {}).items():
            for k in ("rmse", "mae", "abs_rel", "delta1", "rel10"):
                if b[k] is not None:
                    tb.add_scalar(f"eval/region_{name}/{k}", b[k], step)
        if result["seg"] is not None and result["seg"]["miou"] is not None:
            tb.add_scalar("eval/miou", result["seg"]["miou"], step)
    if worst:
        worst_frames_png(out / "worst_frames.png", worst, result["config"]["max_depth"])
    else:   # no frame with valid truth: an earlier run's picture must not pass for this one
        (out / "worst_frames.png").unlink(missing_ok=True)


def _slug(predictor: Predictor) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in predictor.name) or "eval"


def run(cfg: Any) -> int:
    """``distill eval``: one source on one split; prints the table and where it went. Under
    ``torchrun`` each rank evaluates its share and rank 0 writes the one result."""
    from distill.eval.predictors import build_predictor

    ecfg = to_dataclass(EvalConfig, cfg.metrics, "metrics")
    device = str(cfg.get("device", "cpu"))
    info = setup("cuda" if device.startswith("cuda") else "cpu")
    try:
        shard = resolve_shard(None, info.rank, info.world_size)
        predictor = build_predictor(cfg.get("checkpoint"), cfg.get("bundle"),
                                    cfg.get("predictions"), bool(cfg.get("teacher_labels")),
                                    rank_device(device, info.local_rank if info.enabled
                                                else None),
                                    str(cfg.get("weights", "auto")))
        data_cfg = dict(cfg.dataset)
        if cfg.get("data"):
            data_cfg["path"] = str(cfg.data)
        dataset, paths = eval_dataset(data_cfg, cfg.get("split"), predictor.input_size)
        hyb = to_dataclass(HybridConfig, data_cfg.get("hybrid"), "dataset.hybrid")
        # named after what it holds: the source, the data and the split
        data_name = "+".join(Path(p).name for p in paths) or "data"
        out = Path(str(cfg.out)) if cfg.get("out") else \
            Path("runs") / "eval" / _slug(predictor) / f"{data_name}_{cfg.get('split')}"
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        result = evaluate(predictor, dataset, ecfg, hyb, int(cfg.batch_size),
                          int(cfg.num_workers), bool(cfg.get("progress", True)), shard, info,
                          out)
        seconds = time.perf_counter() - t0
    finally:
        cleanup(info)
    if not info.main:
        return 0
    result = {"source": predictor.describe(),
              "data": {"paths": paths, "split": cfg.get("split")}, **result,
              "run": {"processes": info.world_size, "seconds": seconds,
                      "frames_per_s": result["frames"] / seconds if seconds > 0 else None}}
    title = f"{predictor.name} on {', '.join(Path(p).name for p in paths)} ({cfg.get('split')})"
    write_outputs(result, out, title)
    print(markdown(result, title))
    rate = result["run"]["frames_per_s"]
    print(f"{result['frames']} frames in {seconds:.1f} s ({rate:.2f} frames/s"
          f"{f', {info.world_size} processes' if info.enabled else ''})")
    print(f"wrote {out / 'metrics.json'}, {out / 'metrics.md'}, {out / 'tb'}"
          + (f", {out / 'worst_frames.png'}" if (out / "worst_frames.png").exists() else ""))
    return 0
