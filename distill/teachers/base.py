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

    ``size`` [H, W] resizes to exactly that, or with ``keep_aspect_ratio`` scales both sides
    by the one of the two factors closer to 1 (transformers' DPT rule); otherwise
    ``short_side`` scales the short side to that length keeping the aspect ratio. Both sides
    are then rounded to a multiple of ``multiple_of`` (a ViT's patch size). RGB times
    ``rescale_factor`` (1/255 unset) is normalised by ``mean``/``std``.

    ``backend`` says whose resampling: ``opencv`` (unset: ``cv2.resize`` in, bilinear back to
    the frame) or ``transformers``, as its torchvision image processor and
    ``post_process_depth_estimation`` do (``torchvision`` resize with antialiasing on the
    uint8 image, the fused rescale-and-normalise, bicubic back to the frame), so a model
    saved with ``save_pretrained`` sees exactly what its own pipeline feeds it.
    """

    size: list[int] | None = None
    short_side: int | None = None
    multiple_of: int = 1
    mean: list[float] = field(default_factory=lambda: [0.485, 0.456, 0.406])
    std: list[float] = field(default_factory=lambda: [0.229, 0.224, 0.225])
    interpolation: str = "cubic"   # cubic | linear | area | nearest
    keep_aspect_ratio: bool | None = None   # unset: false
    rescale_factor: float | None = None     # unset: 1 / 255
    backend: str | None = None              # opencv (unset) | transformers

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
        if self.backend not in (None, *BACKENDS):
            raise ConfigError(f"teacher.input.backend: one of {list(BACKENDS)} or null, got "
                              f"{self.backend!r}")
        if self.backend == "transformers" and self.interpolation == "area":
            raise ConfigError("teacher.input.interpolation=area has no torchvision equivalent "
                              "(backend=transformers): use cubic, linear or nearest")
        if self.rescale_factor is not None and not self.rescale_factor > 0:
            raise ConfigError(f"teacher.input.rescale_factor must be > 0, got "
                              f"{self.rescale_factor}")

    def network_size(self, h: int, w: int) -> tuple[int, int]:
        if self.size is not None:
            sh, sw = self.size[0] / h, self.size[1] / w
            if self.keep_aspect_ratio:   # scale as little as possible: the factor nearer 1
                sh = sw = sw if abs(1 - sw) < abs(1 - sh) else sh
            nh, nw = h * sh, w * sw
        elif self.short_side is not None:
            s = self.short_side / min(h, w)
            nh, nw = h * s, w * s
        else:
            nh, nw = h, w
        m = self.multiple_of
        return max(m, int(round(nh / m)) * m), max(m, int(round(nw / m)) * m)


BACKENDS = ("opencv", "transformers")
_INTERP = {"cubic": cv2.INTER_CUBIC, "linear": cv2.INTER_LINEAR, "area": cv2.INTER_AREA,
           "nearest": cv2.INTER_NEAREST}


def preprocess(rgb: np.ndarray, spec: TeacherInput) -> np.ndarray:
    """(B, H, W, 3) uint8 -> (B, 3, h, w) float32, resized and normalised."""
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
        raise InputError(f"teacher input must be (B, H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    h, w = rgb.shape[1:3]
    nh, nw = spec.network_size(h, w)
    rf = 1.0 / 255.0 if spec.rescale_factor is None else float(spec.rescale_factor)
    if spec.backend == "transformers":
        return _preprocess_torchvision(rgb, (nh, nw), spec, rf)
    mean = np.asarray(spec.mean, np.float32)
    std = np.asarray(spec.std, np.float32)
    out = np.empty((len(rgb), 3, nh, nw), np.float32)
    for i, im in enumerate(rgb):
        if (nh, nw) != (h, w):
            im = cv2.resize(im, (nw, nh), interpolation=_INTERP[spec.interpolation])
        x = im.astype(np.float32) / 255.0 if spec.rescale_factor is None else \
            im.astype(np.float32) * np.float32(rf)
        out[i] = ((x - mean) / std).transpose(2, 0, 1)
    return out


def _preprocess_torchvision(rgb: np.ndarray, size: tuple[int, int], spec: TeacherInput,
                            rf: float) -> np.ndarray:
    """transformers' torchvision image processor: resize the uint8 image with antialiasing,
    then ``(x - mean / rf) / (std / rf)`` in float32 (its fused rescale and normalise)."""
    import torch
    from torchvision.transforms.v2 import InterpolationMode
    from torchvision.transforms.v2 import functional as tvf

    mode = {"cubic": InterpolationMode.BICUBIC, "linear": InterpolationMode.BILINEAR,
            "nearest": InterpolationMode.NEAREST}[spec.interpolation]
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2)
    if tuple(x.shape[-2:]) != size:
        x = tvf.resize(x, list(size), interpolation=mode, antialias=True)
    mean = torch.tensor(spec.mean) * (1.0 / rf)
    std = torch.tensor(spec.std) * (1.0 / rf)
    return tvf.normalize(x.to(torch.float32), mean.tolist(), std.tolist()).numpy()


def _as_bhw(raw: np.ndarray, where: str) -> np.ndarray:
    """Network output (B, h', w') or (B, 1, h', w') -> (B, h', w') float32."""
    raw = np.asarray(raw, np.float32)
    if raw.ndim == 4 and raw.shape[1] == 1:
        raw = raw[:, 0]
    if raw.ndim != 3:
        raise InputError(f"{where}: expected depth output (B, H, W) or (B, 1, H, W), got "
                         f"{raw.shape}")
    return raw


def output_to_frame(raw: np.ndarray, h: int, w: int, spec: TeacherInput,
                    where: str) -> np.ndarray:
    """Network output back at the frame size, as ``spec.backend`` resamples it: bilinear
    (opencv) or transformers' ``post_process_depth_estimation`` (bicubic, torch)."""
    if spec.backend != "transformers":
        return to_frame_size(raw, h, w, where)
    import torch

    raw = _as_bhw(raw, where)
    if raw.shape[1:] == (h, w):
        return raw
    t = torch.nn.functional.interpolate(torch.from_numpy(raw)[:, None], size=(h, w),
                                        mode="bicubic", align_corners=False)
    return t[:, 0].numpy()


def to_frame_size(raw: np.ndarray, h: int, w: int, where: str) -> np.ndarray:
    """Network output (B, h', w') or (B, 1, h', w') -> (B, H, W) float32 (bilinear)."""
    raw = _as_bhw(raw, where)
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
