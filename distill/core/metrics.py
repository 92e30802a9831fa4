"""Depth and segmentation metrics, shared by training-time validation and ``distill eval``.

Depth (Eigen et al.; REFERENCE.md), over valid truth pixels (``min_depth <= g <= max_depth``
and a positive prediction), computed **per image and then averaged over images**:

    abs_rel = mean |p - g| / g          sq_rel = mean (p - g)^2 / g
    rmse = sqrt(mean (p - g)^2)         rmse_log = sqrt(mean (ln p - ln g)^2)
    log10 = mean |log10 p - log10 g|    silog = 100 * sqrt(mean e^2 - (mean e)^2), e = ln p - ln g
    mae = mean |p - g|                  delta_k = share of max(p / g, g / p) < 1.25^k
    rel10 = share of |p - g| / g < 0.10 (a floor point 14 % short at a 0.35 m camera height
            rises above the costmap's 5 cm band: the costmap needs this, not delta1)

An image without a single valid pixel is skipped and counted (``skipped``), never a NaN in
the average. Predictions may first be aligned per image to the truth: ``none``, ``median``
(p * median(g) / median(p), the paper's DA3 row) or ``lsq`` (least-squares scale and shift).

Segmentation: a confusion matrix over the six classes with the ignore index, giving per-class
IoU and mIoU (the mean over classes that occur in truth or prediction). Predicted ids
outside the classes (255: no prediction) are left out like ignored truth.

Accumulators keep sums, so partial results from several processes add up exactly
(:meth:`DepthMetrics.merge`; the trainer all-reduces :meth:`DepthMetrics.state`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.core.errors import InputError

DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "silog", "mae",
              "delta1", "delta2", "delta3", "rel10")
ALIGNMENTS = ("none", "median", "lsq")


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().float().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def align(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, mode: str) -> np.ndarray:
    """Per-image alignment of a prediction to the truth over ``mask``."""
    if mode == "none" or not mask.any():
        return pred
    p, g = pred[mask], gt[mask]
    if mode == "median":
        mp = np.median(p)
        return pred * (np.median(g) / mp) if mp > 0 else pred
    if mode == "lsq":
        A = np.stack([p, np.ones_like(p)], 1)
        (s, t), *_ = np.linalg.lstsq(A, g, rcond=None)
        return pred * s + t
    raise InputError(f"alignment must be one of {ALIGNMENTS}, got {mode!r}")


def image_depth_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray
                        ) -> dict[str, float] | None:
    """The metrics of one image over ``mask`` (None when no pixel is valid)."""
    m = mask & (pred > 0) & np.isfinite(pred)
    if not m.any():
        return None
    p, g = pred[m], gt[m]
    err = p - g
    e = np.log(p) - np.log(g)
    ratio = np.maximum(p / g, g / p)
    return {
        "abs_rel": float(np.mean(np.abs(err) / g)),
        "sq_rel": float(np.mean(err ** 2 / g)),
        "rmse": float(np.sqrt(np.mean(err ** 2))),
        "rmse_log": float(np.sqrt(np.mean(e ** 2))),
        "log10": float(np.mean(np.abs(np.log10(p) - np.log10(g)))),
        "silog": float(100.0 * np.sqrt(max(np.mean(e ** 2) - np.mean(e) ** 2, 0.0))),
        "mae": float(np.mean(np.abs(err))),
        "delta1": float(np.mean(ratio < 1.25)),
        "delta2": float(np.mean(ratio < 1.25 ** 2)),
        "delta3": float(np.mean(ratio < 1.25 ** 3)),
        "rel10": float(np.mean(np.abs(err) < 0.10 * g)),
    }


@dataclass
class DepthMetrics:
    """Per-image depth metrics averaged over images; feed batches with :meth:`update`."""

    min_depth: float = 1e-3
    max_depth: float = 10.0
    alignment: str = "none"
    band: tuple[float, float] | None = None  # only truth within [lo, hi) metres counts
    sums: dict[str, float] = field(default_factory=lambda: dict.fromkeys(DEPTH_KEYS, 0.0))
    images: int = 0
    skipped: int = 0

    def __post_init__(self) -> None:
        if self.alignment not in ALIGNMENTS:
            raise InputError(f"alignment must be one of {ALIGNMENTS}, got {self.alignment!r}")

    def valid_mask(self, gt: np.ndarray) -> np.ndarray:
        m = np.isfinite(gt) & (gt >= self.min_depth) & (gt <= self.max_depth)
        if self.band is not None:
            m &= (gt >= self.band[0]) & (gt < self.band[1])
        return m

    def update(self, pred, gt, mask=None) -> None:
        """pred, gt: (B, 1, H, W) / (B, H, W) / (H, W) metres (tensors or arrays)."""
        p, g = _np(pred), _np(gt)
        if p.shape != g.shape:
            raise ValueError(f"prediction shape {p.shape} != truth shape {g.shape}")
        p = p.reshape(-1, *p.shape[-2:])
        g = g.reshape(-1, *g.shape[-2:])
        extra = None if mask is None else _np(mask).reshape(g.shape).astype(bool)
        for i in range(len(g)):
            self.add(self.row(p[i], g[i], None if extra is None else extra[i]))

    def row(self, pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None
            ) -> dict[str, float] | None:
        """One (H, W) image's metrics (None: no valid truth pixel), without adding them: a
        pass split over processes gathers the rows and adds them in frame order, so its sums
        are the one-process sums to the last bit."""
        m = self.valid_mask(gt)
        if mask is not None:
            m &= mask
        return image_depth_metrics(align(pred, gt, m & (pred > 0), self.alignment), gt, m)

    def add(self, row: dict[str, float] | None) -> None:
        if row is None:
            self.skipped += 1
            return
        self.images += 1
        for k, v in row.items():
            self.sums[k] += v

    def compute(self) -> dict[str, float | int | None]:
        out: dict[str, float | int | None] = {
            k: (self.sums[k] / self.images if self.images else None) for k in DEPTH_KEYS}
        out["images"], out["skipped"] = self.images, self.skipped
        return out

    def state(self) -> np.ndarray:
        """Sums and counts as one float64 vector (all-reduce it across ranks, then load)."""
        return np.array([*(self.sums[k] for k in DEPTH_KEYS), self.images, self.skipped],
                        np.float64)

    def load_state(self, vec: np.ndarray) -> None:
        vec = np.asarray(vec, np.float64)
        self.sums = {k: float(v) for k, v in zip(DEPTH_KEYS, vec[:len(DEPTH_KEYS)], strict=True)}
        self.images, self.skipped = int(round(vec[-2])), int(round(vec[-1]))

    def merge(self, other: DepthMetrics) -> None:
        self.load_state(self.state() + other.state())


@dataclass
class SegMetrics:
    """Confusion-matrix IoU over the six classes; ``ignore_index`` pixels are left out."""

    num_classes: int = len(CLASSES)
    ignore_index: int = IGNORE_INDEX
    confusion: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.confusion is None:
            self.confusion = np.zeros((self.num_classes, self.num_classes), np.int64)

    def update(self, pred_labels, target) -> None:
        """pred_labels, target: integer class maps of the same shape (or logits (B, C, H, W)
        for ``pred_labels``, argmax-ed here)."""
        p = pred_labels
        if hasattr(p, "detach") and p.dim() == 4:
            p = p.argmax(1)
        p, t = _np(p).astype(np.int64).ravel(), _np(target).astype(np.int64).ravel()
        if p.shape != t.shape:
            raise ValueError(f"prediction size {p.size} != target size {t.size}")
        # a label map's 255 (no prediction, e.g. a frame without saved labels) is left out
        keep = ((t != self.ignore_index) & (t >= 0) & (t < self.num_classes)
                & (p >= 0) & (p < self.num_classes))
        idx = t[keep] * self.num_classes + p[keep]
        self.confusion += np.bincount(idx, minlength=self.num_classes ** 2).reshape(
            self.num_classes, self.num_classes)

    def compute(self) -> dict[str, float | dict[str, float | None] | None]:
        c = self.confusion.astype(np.float64)
        tp = np.diag(c)
        union = c.sum(0) + c.sum(1) - tp
        iou = np.where(union > 0, tp / np.maximum(union, 1), np.nan)
        present = union > 0
        names = CLASSES if self.num_classes == len(CLASSES) else tuple(
            str(i) for i in range(self.num_classes))
        return {"miou": float(iou[present].mean()) if present.any() else None,
                "iou": {n: (float(v) if np.isfinite(v) else None)
                        for n, v in zip(names, iou, strict=True)},
                "pixel_acc": float(tp.sum() / c.sum()) if c.sum() else None}

    def state(self) -> np.ndarray:
        return self.confusion.astype(np.float64).ravel()

    def load_state(self, vec: np.ndarray) -> None:
        self.confusion = np.rint(np.asarray(vec)).astype(np.int64).reshape(
            self.num_classes, self.num_classes)
