"""Joint augmentation and resizing of a training sample (image plus its dense maps).

The paper's deployment set (V5 onward): random rotation (+-10 deg), scale jitter
(0.85-1.15), Gaussian blur, JPEG artifacts and random cutout; we add horizontal flip and an
optional colour jitter. Probabilities are ours (the paper gives none): see ``conf/aug/``.

Rules:

* Geometry (flip, rotation, scale) is one transform applied identically to the image and to
  every other map of the sample (ToF, confidence, teacher, target, target mask, source map,
  truth, segmentation). Only the image is interpolated (bilinear); every other map uses
  NEAREST, so invalid zeros never blend into valid depth and labels stay labels. Pixels
  brought in from outside the frame are 0 (invalid depth, no target) and 255 for ``seg``.
* Scale jitter zooms about the image centre and keeps the metric depth values: a zoom is a
  change of focal length, which leaves the distance of every surface unchanged.
* Photometric changes (colour, blur, JPEG, cutout) touch the image only. Cutout is an
  image-only occlusion: the targets under a hole are kept, so the student learns to infer
  depth behind occluders, the way it must fill ToF holes at run time.
* Randomness comes only from the ``torch.Generator`` passed per call, so a sample is a pure
  function of its seed (the dataset derives it from seed, epoch and index).

Resizing to the training size (default 240x320) happens before augmentation, in NumPy:
area (shrinking) or bilinear (enlarging) for the image, exact nearest for the rest. The
frame is resized whole (no crop), so a different aspect ratio is stretched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from omegaconf import OmegaConf
from torchvision import tv_tensors
from torchvision.transforms.v2 import InterpolationMode
from torchvision.transforms.v2 import functional as F

from distill.config import ConfigError, conf_dir, to_dataclass
from distill.core.classes import IGNORE_INDEX
from distill.data.resize import resize_image, resize_nearest

IMAGE_KEY = "image"
FILL: dict[str, int] = {"seg": IGNORE_INDEX}
"""Value brought in from outside the frame, per map; every other map gets 0."""
CUTOUT_FILL = (124, 116, 104)
"""Cutout colour: the ImageNet mean in uint8, so a hole is ~0 after normalisation."""


@dataclass
class AugConfig:
    """Per-op probabilities and ranges; every probability 0 (the default) disables all.

    hflip_p: horizontal flip. rotate_p, rotate_deg: rotation by U(-deg, deg) degrees.
    scale_p, scale_range: zoom factor U(lo, hi) (> 1 zooms in). blur_p, blur_sigma: Gaussian
    blur with sigma U(lo, hi) pixels. jpeg_p, jpeg_quality: re-encode at quality in [lo, hi].
    cutout_p, cutout_holes, cutout_size: [lo, hi] holes, each side U(lo, hi) of the image
    side. color_p, brightness, contrast, saturation: factors U(1 - x, 1 + x).
    """

    hflip_p: float = 0.0
    rotate_p: float = 0.0
    rotate_deg: float = 10.0
    scale_p: float = 0.0
    scale_range: tuple[float, float] = (0.85, 1.15)
    blur_p: float = 0.0
    blur_sigma: tuple[float, float] = (0.1, 1.5)
    jpeg_p: float = 0.0
    jpeg_quality: tuple[int, int] = (30, 90)
    cutout_p: float = 0.0
    cutout_holes: tuple[int, int] = (1, 3)
    cutout_size: tuple[float, float] = (0.1, 0.3)
    color_p: float = 0.0
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_p") and not 0.0 <= float(v) <= 1.0:
                raise ConfigError(f"aug.{f.name}: probability must be in [0, 1], got {v}")
            if f.type.startswith("tuple"):
                if not isinstance(v, list | tuple) or len(v) != 2 or v[0] > v[1]:
                    raise ConfigError(f"aug.{f.name}: expected [lo, hi] with lo <= hi, got {v}")
                setattr(self, f.name, (v[0], v[1]))
        if self.scale_range[0] <= 0 or self.blur_sigma[0] <= 0:
            raise ConfigError("aug: scale_range and blur_sigma must be positive")
        if not (1 <= self.jpeg_quality[0] and self.jpeg_quality[1] <= 100):
            raise ConfigError(f"aug.jpeg_quality: must lie in [1, 100], got {self.jpeg_quality}")
        if self.cutout_holes[0] < 0 or not 0 < self.cutout_size[1] <= 1:
            raise ConfigError("aug: cutout_holes must be >= 0 and cutout_size in (0, 1]")

    @property
    def enabled(self) -> bool:
        return any(getattr(self, f.name) > 0 for f in fields(self) if f.name.endswith("_p"))

    @classmethod
    def preset(cls, name: str) -> AugConfig:
        """The preset ``conf/aug/<name>.yaml`` (``none`` or ``deploy``)."""
        path = Path(conf_dir()) / "aug" / f"{name}.yaml"
        if not path.is_file():
            raise ConfigError(f"{path}: no augmentation preset '{name}'")
        return to_dataclass(cls, OmegaConf.load(path), str(path))


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g).item())


def _fires(g: torch.Generator, p: float) -> bool:
    return bool(torch.rand((), generator=g).item() < p)


class JointAugment:
    """Applies :class:`AugConfig` to a sample dict of CPU tensors.

    ``sample["image"]`` is (3, H, W) uint8. Every other tensor whose last two dims are
    (H, W) is a map ((H, W) or (C, H, W), any dtype incl. bool) and gets the geometry only;
    anything else (scalars, strings) passes through unchanged.
    """

    def __init__(self, cfg: AugConfig | None = None, fill: dict[str, int] | None = None):
        self.cfg = cfg or AugConfig()
        self.fill = dict(FILL if fill is None else fill)

    def __call__(self, sample: dict[str, Any], generator: torch.Generator) -> dict[str, Any]:
        c, g = self.cfg, generator
        img = sample[IMAGE_KEY]
        if not (isinstance(img, torch.Tensor) and img.dtype == torch.uint8 and img.ndim == 3
                and img.shape[0] == 3):
            what = f"{getattr(img, 'dtype', type(img))} {tuple(getattr(img, 'shape', ()))}"
            raise ValueError(f"sample['image'] must be a (3, H, W) uint8 tensor, got {what}")
        hw = tuple(img.shape[-2:])
        maps = [k for k, v in sample.items() if k != IMAGE_KEY and isinstance(v, torch.Tensor)
                and v.ndim >= 2 and tuple(v.shape[-2:]) == hw]
        out = dict(sample)

        flip = _fires(g, c.hflip_p)
        angle = _uniform(g, -c.rotate_deg, c.rotate_deg) if _fires(g, c.rotate_p) else 0.0
        zoom = _uniform(g, *c.scale_range) if _fires(g, c.scale_p) else 1.0
        for k in [IMAGE_KEY, *maps]:
            x = out[k]
            if flip:
                x = F.horizontal_flip(x)
            if angle != 0.0 or zoom != 1.0:
                x = self._affine(k, x, angle, zoom)
            out[k] = x

        img = out[IMAGE_KEY]
        if _fires(g, c.color_p):
            img = F.adjust_brightness(img, _uniform(g, 1 - c.brightness, 1 + c.brightness))
            img = F.adjust_contrast(img, _uniform(g, 1 - c.contrast, 1 + c.contrast))
            img = F.adjust_saturation(img, _uniform(g, 1 - c.saturation, 1 + c.saturation))
        if _fires(g, c.blur_p):
            sigma = _uniform(g, *c.blur_sigma)
            k = min(2 * math.ceil(3 * sigma) + 1, 2 * ((min(hw) - 1) // 2) + 1)
            if k >= 3:
                img = F.gaussian_blur(img, [k, k], [sigma, sigma])
        if _fires(g, c.jpeg_p):
            lo, hi = c.jpeg_quality
            q = int(torch.randint(int(lo), int(hi) + 1, (), generator=g).item())
            img = jpeg(img, q)
        if _fires(g, c.cutout_p):
            img = self._cutout(img, g)
        out[IMAGE_KEY] = img
        return out

    def _affine(self, key: str, x: torch.Tensor, angle: float, zoom: float) -> torch.Tensor:
        kw = {"angle": angle, "translate": [0.0, 0.0], "scale": zoom, "shear": [0.0, 0.0]}
        if key == IMAGE_KEY:
            y = F.affine(tv_tensors.Image(x), interpolation=InterpolationMode.BILINEAR,
                         fill=0, **kw)
        else:
            y = F.affine(tv_tensors.Mask(x), fill=self.fill.get(key, 0), **kw)  # NEAREST
        return y.as_subclass(torch.Tensor)

    def _cutout(self, img: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        c = self.cfg
        h, w = img.shape[-2:]
        img = img.clone()
        colour = torch.tensor(CUTOUT_FILL, dtype=img.dtype).view(3, 1, 1)
        n = int(torch.randint(c.cutout_holes[0], c.cutout_holes[1] + 1, (), generator=g))
        for _ in range(n):
            hh = max(1, round(_uniform(g, *c.cutout_size) * h))
            ww = max(1, round(_uniform(g, *c.cutout_size) * w))
            top = int(torch.randint(0, h - hh + 1, (), generator=g))
            left = int(torch.randint(0, w - ww + 1, (), generator=g))
            img[:, top:top + hh, left:left + ww] = colour
        return img


def jpeg(img: torch.Tensor, quality: int) -> torch.Tensor:
    """Re-encode a (3, H, W) uint8 RGB tensor as JPEG at ``quality`` (OpenCV codec)."""
    bgr = cv2.cvtColor(img.permute(1, 2, 0).numpy(), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode the augmented image")
    rgb = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return torch.from_numpy(rgb).permute(2, 0, 1).contiguous()


def resize_sample(arrays: dict[str, np.ndarray], size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Resize every (H, W[, C]) array to ``size`` = (H, W): the image by area (shrinking) or
    bilinear (enlarging), everything else by exact nearest (bool maps stay bool); see
    :mod:`distill.data.resize` for the pixel-centre convention they share."""
    return {k: resize_image(a, size) if k == IMAGE_KEY else resize_nearest(a, size)
            for k, a in arrays.items()}
