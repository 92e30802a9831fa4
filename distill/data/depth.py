"""Depth map conventions shared by every stage: float32 metres, 0 = invalid.

``clean_depth`` applies them to anything a sensor or a file gives (NaN, inf and values
<= 0 become 0), ``invalid_fraction`` is the paper's ToF invalidity measure, and the
millimetre encoding of the frame store lives here too.
"""

from __future__ import annotations

import numpy as np

from distill.core.validity import clean_depth, in_range

__all__ = ["clean_depth", "invalid_mask", "invalid_fraction", "TOF_MAX_RANGE"]

TOF_MAX_RANGE = 5.0  # metres: eq. 2's d_max (exclusive), the indoor validity cutoff


def invalid_mask(depth: np.ndarray, max_range: float = TOF_MAX_RANGE) -> np.ndarray:
    """Pixels with no usable depth: 0, negative, non-finite, or at or beyond ``max_range``
    (eq. 2's range test, :func:`distill.core.validity.in_range`: ``max_range`` itself is
    invalid)."""
    return ~in_range(depth, 0.0, max_range)


def invalid_fraction(depth: np.ndarray, max_range: float = TOF_MAX_RANGE) -> float:
    """Share of invalid pixels (paper: "d = 0 or d > 5 m, per pixel")."""
    return float(invalid_mask(depth, max_range).mean()) if np.size(depth) else 0.0


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres -> uint16 millimetres; NaN, inf, <= 0 and beyond 65.535 m become 0 (invalid)."""
    d = np.asarray(depth_m, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0) & (d * 1000.0 < 65535.5)
    out = np.zeros(d.shape, np.uint16)
    out[ok] = np.clip(np.rint(d[ok] * 1000.0), 0, 65535).astype(np.uint16)
    return out


def mm_to_depth(mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> float32 metres (0 stays 0)."""
    return mm.astype(np.float32) * np.float32(1e-3)
