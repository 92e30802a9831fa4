"""One interface for depth teachers: an RGB batch in, raw depth out, with its kind.

A teacher turns ``(B, H, W, 3)`` uint8 RGB frames into ``(B, H, W)`` float32 raw output at
the frames' resolution, of one :data:`~distill.data.framestore.TEACHER_KINDS` kind
(``metric_depth``, ``relative_depth``, ``relative_disparity``): the dataset aligns relative
output to metres per frame with the ToF (:mod:`distill.data.hybrid`). How the network wants
its input (size, aspect handling, normalisation) comes from :class:`TeacherInput`, never
from sizes hard-coded here; Depth Anything models, for example, take a 518-pixel short side
in multiples of 14 with ImageNet statistics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from distill.config import ConfigError
from distill.core.errors import InputError
from distill.data.framestore import TEACHER_KINDS, Frame


@dataclass
class TeacherInput:
    """How frames become network input (``teacher.input`` in ``conf/teacher/*.yaml``).

    ``size`` [H, W] resizes to exactly that; otherwise ``short_side`` scales the short side
    to that length keeping the aspect ratio. Both sides are then rounded to a multiple of
    ``multiple_of`` (a ViT's patch size). ``mean``/``std`` normalise RGB in [0, 1].
    """

    size: list[int] | None = None
    short_side: int | None = None
    multiple_of: int = 1
    mean: list[float] = field(default_factory=lambda: [0.485, 0.456, 0.406])
    std: list[float] = field(default_factory=lambda: [0.229, 0.224, 0.225])
    interpolation: str = "cubic"   # cubic | linear | area

    def __post_init__(self) -> None:
        if self.size is not None and (len(self.size) != 2 or min(self.size) < 1):
            raise ConfigError(f"teacher.input.size: expected [height, width], got {self.size}")
        if self.multiple_of < 1:
            raise ConfigError(f"teacher.input.multiple_of must be >= 1, got {self.multiple_of}")
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise ConfigError("teacher.input.mean/std: three values each, std > 0")
        if self.interpolation not in _INTERP:
            raise ConfigError(f"teacher.input.interpolation: one of {sorted(_INTERP)}, got "
                              f"{self.interpolation!r}")

    def network_size(self, h: int, w: int) -> tuple[int, int]:
        if self.size is not None:
            nh, nw = int(self.size[0]), int(self.size[1])
        elif self.short_side is not None:
            s = self.short_side / min(h, w)
            nh, nw = h * s, w * s
        else:
            nh, nw = h, w
        m = self.multiple_of
        return max(m, int(round(nh / m)) * m), max(m, int(round(nw / m)) * m)


_INTERP = {"cubic": cv2.INTER_CUBIC, "linear": cv2.INTER_LINEAR, "area": cv2.INTER_AREA}


def preprocess(rgb: np.ndarray, spec: TeacherInput) -> np.ndarray:
    """(B, H, W, 3) uint8 -> (B, 3, h, w) float32, resized and normalised."""
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"teacher input must be (B, H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    h, w = rgb.shape[1:3]
    nh, nw = spec.network_size(h, w)
    mean = np.asarray(spec.mean, np.float32)
    std = np.asarray(spec.std, np.float32)
    out = np.empty((len(rgb), 3, nh, nw), np.float32)
    for i, im in enumerate(rgb):
        if (nh, nw) != (h, w):
            im = cv2.resize(im, (nw, nh), interpolation=_INTERP[spec.interpolation])
        out[i] = ((im.astype(np.float32) / 255.0 - mean) / std).transpose(2, 0, 1)
    return out


def to_frame_size(raw: np.ndarray, h: int, w: int, where: str) -> np.ndarray:
    """Network output (B, h', w') or (B, 1, h', w') -> (B, H, W) float32 (bilinear)."""
    raw = np.asarray(raw, np.float32)
    if raw.ndim == 4 and raw.shape[1] == 1:
        raw = raw[:, 0]
    if raw.ndim != 3:
        raise InputError(f"{where}: expected depth output (B, H, W) or (B, 1, H, W), got "
                         f"{raw.shape}")
    if raw.shape[1:] == (h, w):
        return raw
    return np.stack([cv2.resize(r, (w, h), interpolation=cv2.INTER_LINEAR) for r in raw])


def check_kind(kind: str, where: str) -> str:
    if kind not in TEACHER_KINDS:
        raise ConfigError(f"{where}: teacher kind must be one of {list(TEACHER_KINDS)}, "
                          f"got {kind!r}")
    return kind


class Teacher(Protocol):
    """``predict(rgb, frames)``: frames are the store's frames of the batch (the simulated
    teacher reads their true depth; model teachers only use ``rgb``)."""

    kind: str
    name: str
    needs: tuple[str, ...]   # store modalities read besides rgb

    def predict(self, rgb: np.ndarray, frames: list[Frame]) -> np.ndarray: ...
