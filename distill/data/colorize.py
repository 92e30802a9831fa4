"""Colour maps for depth, confidence, segmentation and hybrid-target source maps.

Shared by ``distill data show`` and the eval/runtime plots so that one colour always means
one thing: depth uses a turbo map over a *fixed* metric range (so panels and frames compare),
invalid depth (0, NaN, inf, and for a sensor beyond its valid range: ToF d > 5 m in the paper)
is drawn in :data:`INVALID_COLOR` (magenta, which turbo never produces), classes and target
sources have fixed palettes. The invalid *fraction* is one definition for the whole project,
:func:`distill.data.depth.invalid_fraction`. Only numpy and OpenCV are used, so the runtime
can import this module without matplotlib. All outputs are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

import cv2
import numpy as np

from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.core.errors import InputError
from distill.data.depth import invalid_mask

INVALID_COLOR: tuple[int, int, int] = (255, 0, 255)
"""Marker for invalid depth / confidence pixels (magenta)."""

DEFAULT_MAX_DEPTH = 6.0
"""Top of the default depth colour scale in metres (indoor ToF range with margin)."""


def _cv2_lut(code: int) -> np.ndarray:
    """A 256-entry RGB lookup table from one of OpenCV's colour maps."""
    ramp = np.arange(256, dtype=np.uint8).reshape(-1, 1)
    return np.ascontiguousarray(cv2.applyColorMap(ramp, code)[:, 0, ::-1])


TURBO_LUT: np.ndarray = _cv2_lut(cv2.COLORMAP_TURBO)
"""(256, 3) uint8 RGB: near = dark blue, far = dark red."""
VIRIDIS_LUT: np.ndarray = _cv2_lut(cv2.COLORMAP_VIRIDIS)
"""(256, 3) uint8 RGB for confidence in [0, 1]."""
INFERNO_LUT: np.ndarray = _cv2_lut(cv2.COLORMAP_INFERNO)
"""(256, 3) uint8 RGB for unitless (per-frame normalised) values, e.g. raw teacher output."""

CLASS_PALETTE: np.ndarray = np.array([
    (196, 160, 110),  # floor: tan
    (150, 150, 165),  # wall: grey-blue
    (220, 30, 60),    # person: red
    (50, 140, 50),    # furniture: green
    (0, 210, 240),    # glass: cyan
    (250, 150, 20),   # other: orange
], np.uint8)
"""(6, 3) uint8 RGB, one row per class in :data:`distill.core.classes.CLASSES` order."""
IGNORE_COLOR: tuple[int, int, int] = (0, 0, 0)
"""Colour of the ignore label (255)."""

SOURCE_NAMES: tuple[str, ...] = ("none", "ToF", "teacher")
"""Names of the hybrid-target source codes 0, 1, 2 (``distill.data.hybrid.SOURCE_*``)."""
SOURCE_PALETTE: np.ndarray = np.array([
    (40, 40, 40),     # none: no supervision, near black
    (30, 110, 230),   # ToF: blue
    (250, 170, 20),   # teacher: orange
], np.uint8)
"""(3, 3) uint8 RGB indexed by source code."""

assert len(CLASS_PALETTE) == len(CLASSES)


def _apply(t: np.ndarray, valid: np.ndarray, lut: np.ndarray,
           invalid_color: tuple[int, int, int]) -> np.ndarray:
    idx = np.rint(np.clip(np.where(valid, t, 0.0), 0.0, 1.0) * 255.0).astype(np.uint8)
    out = lut[idx]
    out[~valid] = invalid_color
    return out


def colorize_depth(depth: np.ndarray, max_depth: float = DEFAULT_MAX_DEPTH,
                   min_depth: float = 0.0,
                   invalid_color: tuple[int, int, int] = INVALID_COLOR,
                   max_valid: float = float("inf")) -> np.ndarray:
    """Depth (H, W) metres -> RGB on a fixed turbo scale [min_depth, max_depth].

    Pixels that are 0, negative, not finite or at or beyond ``max_valid`` (the sensor's valid
    range, e.g. the ToF's 5 m; inf: no limit) are invalid and get ``invalid_color``; valid
    values outside the scale saturate at the end colours.
    """
    if not max_depth > min_depth:
        raise InputError(f"max_depth ({max_depth}) must be greater than min_depth ({min_depth})")
    d = np.asarray(depth, dtype=np.float32)
    valid = ~invalid_mask(d, max_valid)
    return _apply((d - min_depth) / (max_depth - min_depth), valid, TURBO_LUT, invalid_color)


def colorize_confidence(conf: np.ndarray,
                        invalid_color: tuple[int, int, int] = INVALID_COLOR) -> np.ndarray:
    """Confidence (H, W) in [0, 1] -> RGB (viridis); NaN gets ``invalid_color``."""
    c = np.asarray(conf, dtype=np.float32)
    return _apply(c, np.isfinite(c), VIRIDIS_LUT, invalid_color)


def normalize_per_frame(x: np.ndarray, lo_pct: float = 2.0,
                        hi_pct: float = 98.0) -> tuple[np.ndarray, float, float]:
    """Map finite values to [0, 1] between their lo/hi percentiles (NaN stays NaN).

    Returns (normalised, lo, hi). For unitless outputs such as relative teacher depth; a
    constant image maps to 0.
    """
    a = np.asarray(x, dtype=np.float32)
    finite = np.isfinite(a)
    if not finite.any():
        return np.full(a.shape, np.nan, np.float32), float("nan"), float("nan")
    lo, hi = np.percentile(a[finite], [lo_pct, hi_pct])
    span = hi - lo if hi > lo else 1.0
    out = np.clip((a - lo) / span, 0.0, 1.0).astype(np.float32)
    out[~finite] = np.nan
    return out, float(lo), float(hi)


def colorize_unitless(x: np.ndarray,
                      invalid_color: tuple[int, int, int] = INVALID_COLOR) -> np.ndarray:
    """Values already in [0, 1] (e.g. from :func:`normalize_per_frame`) -> RGB (inferno)."""
    a = np.asarray(x, dtype=np.float32)
    return _apply(a, np.isfinite(a), INFERNO_LUT, invalid_color)


def colorize_labels(seg: np.ndarray) -> np.ndarray:
    """Class ids (H, W) -> RGB with :data:`CLASS_PALETTE`; 255 (ignore) -> :data:`IGNORE_COLOR`.

    Raises ValueError on ids that are neither a class nor the ignore index.
    """
    s = np.asarray(seg)
    known = (s < len(CLASSES)) | (s == IGNORE_INDEX)
    if not known.all():
        bad = sorted(set(np.asarray(s[~known]).reshape(-1).tolist()))[:10]
        raise InputError(f"segmentation ids {bad} are outside 0..{len(CLASSES) - 1} "
                         f"and {IGNORE_INDEX}")
    lut = np.zeros((256, 3), np.uint8)
    lut[: len(CLASSES)] = CLASS_PALETTE
    lut[IGNORE_INDEX] = IGNORE_COLOR
    return lut[s.astype(np.uint8)]


def colorize_source(source: np.ndarray) -> np.ndarray:
    """Hybrid-target source codes (H, W) (0 none, 1 ToF, 2 teacher) -> RGB."""
    s = np.asarray(source)
    if s.size and (s.min() < 0 or s.max() >= len(SOURCE_PALETTE)):
        bad = sorted(set(s[(s < 0) | (s >= len(SOURCE_PALETTE))].reshape(-1).tolist()))[:10]
        raise InputError(f"source codes {bad} are outside 0..{len(SOURCE_PALETTE) - 1} "
                         f"({', '.join(SOURCE_NAMES)})")
    return SOURCE_PALETTE[s.astype(np.intp)]
