"""Fusion (paper eq. 2): ToF where it is valid, calibrated learned depth elsewhere.

The source map says where each fused pixel came from: ``SOURCE_TOF``, ``SOURCE_LEARNED``
or ``SOURCE_NONE`` (no valid ToF and no usable learned depth). Learned depth is used only
inside ``(d_min, learned_max)``.
"""

from __future__ import annotations

import cv2
import numpy as np

from distill.core.validity import in_range

SOURCE_NONE, SOURCE_TOF, SOURCE_LEARNED = 0, 1, 2


def resize_prediction(pred: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A prediction brought to the depth grid (bilinear); NaN-free float32 (NaN and inf
    become 0, no depth). One sum tells a finite prediction, the usual case, from one that
    needs the element-wise pass (a float32 sum: one that overflows takes that pass too)."""
    p = np.asarray(pred, np.float32)
    if not np.isfinite(p.sum()):
        p = np.nan_to_num(p, nan=0.0, posinf=0.0, neginf=0.0)
    if p.shape != tuple(shape):
        p = cv2.resize(p, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
    return p


def fuse(tof: np.ndarray, valid: np.ndarray, learned: np.ndarray | None, d_min: float,
         learned_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(fused depth in metres with 0 = none, source map uint8)."""
    tof = np.asarray(tof, np.float32)
    fused = np.where(valid, tof, np.float32(0.0))
    source = np.where(valid, np.uint8(SOURCE_TOF), np.uint8(SOURCE_NONE))
    if learned is not None:
        if learned.shape != tof.shape:
            raise ValueError(f"learned depth {learned.shape} is not on the depth grid "
                             f"{tof.shape}; resize it first")
        fill = ~valid & in_range(learned, d_min, learned_max)   # eq. 3's range, as in training
        fused = np.where(fill, learned, fused)
        source = np.where(fill, np.uint8(SOURCE_LEARNED), source)
    return fused.astype(np.float32, copy=False), source.astype(np.uint8, copy=False)
