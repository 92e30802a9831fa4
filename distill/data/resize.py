"""Resampling of images, dense maps and camera intrinsics under one pixel convention.

Pixel (u, v) covers [u, u + 1) x [v, v + 1); its centre is (u + 0.5, v + 0.5). Resizing
from width W to W' maps a centre x' to x = (x' + 0.5) * W / W' - 0.5. Every function here
follows that convention, so a depth map resized with :func:`resize_nearest`, a colour image
resized with :func:`resize_image` and intrinsics scaled with :func:`scale_camera` stay
registered. (OpenCV's ``INTER_NEAREST`` does not: it picks ``floor(x' * W / W')``, up to one
source pixel off; ``INTER_NEAREST_EXACT`` picks ``floor((x' + 0.5) * W / W')``.)
"""

from __future__ import annotations

import cv2
import numpy as np

from distill.core.errors import InputError
from distill.data.framestore import Camera

_NEAREST_DTYPES = (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64)


def _size(size_hw: tuple[int, int]) -> tuple[int, int]:
    h, w = (int(v) for v in size_hw)
    if h <= 0 or w <= 0:
        raise InputError(f"resize: target size must be positive (H, W), got {tuple(size_hw)}")
    return h, w


def _keep_channels(src: np.ndarray, out: np.ndarray) -> np.ndarray:
    """OpenCV drops a trailing channel axis of length 1; put it back."""
    return out[..., None] if src.ndim == 3 and out.ndim == 2 else out


def resize_image(img: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """A colour (or grey) image resampled to (H, W): area averaging when shrinking both
    sides, bilinear otherwise. The input is returned unchanged when it has that size."""
    h, w = _size(size_hw)
    if img.shape[:2] == (h, w):
        return img
    shrink = img.shape[0] >= h and img.shape[1] >= w
    out = cv2.resize(np.ascontiguousarray(img), (w, h),
                     interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return _keep_channels(img, out)


def resize_nearest(arr: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """A dense map ((H, W) or (H, W, C): depth, confidence, labels, masks) resampled to
    (H, W) by exact nearest neighbour: values are never mixed, so invalid zeros stay out of
    valid depth and labels stay labels. dtype and channel axis are kept; bool works too."""
    h, w = _size(size_hw)
    a = np.asarray(arr)
    if a.shape[:2] == (h, w):
        return arr
    if a.ndim not in (2, 3):
        raise ValueError(f"resize_nearest: expected (H, W) or (H, W, C), got shape {a.shape}")
    if a.dtype == np.bool_:
        return resize_nearest(a.view(np.uint8), (h, w)).astype(bool)
    if a.dtype not in [np.dtype(t) for t in _NEAREST_DTYPES]:
        raise ValueError(f"resize_nearest: dtype {a.dtype} is not supported (use one of "
                         f"bool, {', '.join(np.dtype(t).name for t in _NEAREST_DTYPES)})")
    out = cv2.resize(np.ascontiguousarray(a), (w, h), interpolation=cv2.INTER_NEAREST_EXACT)
    return _keep_channels(a, out)


def scale_camera(camera: Camera, size_hw: tuple[int, int]) -> Camera:
    """Intrinsics of the same camera for its image resampled to (H, W) (pixel centres:
    ``cx' = (cx + 0.5) * sx - 0.5``, ``fx' = fx * sx``)."""
    h, w = _size(size_hw)
    sx, sy = w / camera.width, h / camera.height
    return Camera(w, h, camera.fx * sx, camera.fy * sy,
                  (camera.cx + 0.5) * sx - 0.5, (camera.cy + 0.5) * sy - 0.5)
