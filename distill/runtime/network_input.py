"""How an image becomes a depth network's input and how its output comes back: the resize,
rescale and normalisation of :class:`NetworkInput`, the resampling of OpenCV or of
transformers' torchvision image processor, and a transformers ``preprocessor_config.json``
read whole (:func:`from_preprocessor`).

Shared by the teachers (``teacher.input``) and the runtime's model YAML (``input``), so an
upstream model sees what its own pipeline feeds it wherever it runs. In the runtime, which
the teachers may import (the runtime stands on core alone). Imports NumPy and
OpenCV (torch and torchvision only for ``backend=transformers``): the onboard runtime can
use it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np

from distill.core.errors import ConfigError, InputError


@dataclass
class NetworkInput:
    """How frames become network input (``teacher.input`` in ``conf/teacher/*.yaml``, ``input``
    in the runtime's model YAML; :attr:`where` names the section in errors).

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
    where: ClassVar[str] = "teacher.input"  # the config section, for the errors

    def __post_init__(self) -> None:
        if self.size is not None and (len(self.size) != 2 or min(self.size) < 1):
            raise ConfigError(f"{self.where}.size: expected [height, width], got {self.size}")
        if self.multiple_of < 1:
            raise ConfigError(f"{self.where}.multiple_of must be >= 1, got {self.multiple_of}")
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise ConfigError(f"{self.where}.mean/std: three values each, std > 0")
        if self.interpolation not in _INTERP:
            raise ConfigError(f"{self.where}.interpolation: one of {sorted(_INTERP)}, got "
                              f"{self.interpolation!r}")
        if self.backend not in (None, *BACKENDS):
            raise ConfigError(f"{self.where}.backend: one of {list(BACKENDS)} or null, got "
                              f"{self.backend!r}")
        if self.backend == "transformers" and self.interpolation == "area":
            raise ConfigError(f"{self.where}.interpolation=area has no torchvision equivalent "
                              "(backend=transformers): use cubic, linear or nearest")
        if self.rescale_factor is not None and not self.rescale_factor > 0:
            raise ConfigError(f"{self.where}.rescale_factor must be > 0, got "
                              f"{self.rescale_factor}")

    def network_size(self, h: int, w: int) -> tuple[int, int]:
        """The network input size for an (h, w) frame."""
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


def preprocess(rgb: np.ndarray, spec: NetworkInput) -> np.ndarray:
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


def _preprocess_torchvision(rgb: np.ndarray, size: tuple[int, int], spec: NetworkInput,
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


def output_to_frame(raw: np.ndarray, h: int, w: int, spec: NetworkInput,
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



# preprocessor_config.json's ``resample`` (PIL's ids) -> NetworkInput.interpolation
_RESAMPLE = {0: "nearest", 2: "linear", 3: "cubic"}
_PROCESSORS = ("DPTImageProcessor", "DPTImageProcessorFast", "DPTImageProcessorPil")


def from_preprocessor(path: Path, spec: NetworkInput, set_norm: bool) -> NetworkInput:
    """``spec`` completed from a transformers ``preprocessor_config.json`` (``path``: the file
    or the folder holding it), read whole as ``DPTImageProcessor`` applies it: the fields
    ``spec`` leaves unset are taken from it, mean and std with ``set_norm``. A folder without
    the file leaves ``spec`` as it is; another processor type or ``do_pad`` is refused."""
    path = Path(path)
    f = path if path.suffix == ".json" else path / "preprocessor_config.json"
    if not f.is_file():
        if path.suffix == ".json":
            raise ConfigError(f"{f}: preprocessor config not found")
        return spec
    try:
        pc = json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"{f}: not valid JSON ({e})") from e
    kind = pc.get("image_processor_type")
    if kind is not None and kind not in _PROCESSORS:
        raise ConfigError(f"{f}: image_processor_type {kind!r} is not one this loader reads "
                          f"({', '.join(_PROCESSORS)}); set {spec.where} (size, "
                          f"keep_aspect_ratio, multiple_of, mean, std) by hand instead")
    if pc.get("do_pad"):
        raise ConfigError(f"{f}: do_pad=true (padding to size_divisor) is not supported; set "
                          f"{spec.where} by hand instead")
    if set_norm:
        if pc.get("do_normalize", True) is False:
            spec.mean, spec.std = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]
        elif pc.get("image_mean") and pc.get("image_std"):
            spec.mean, spec.std = list(pc["image_mean"]), list(pc["image_std"])
    size = pc.get("size") or {}
    if isinstance(size, int):
        size = {"height": size, "width": size}
    if spec.size is None and spec.short_side is None and pc.get("do_resize", True):
        if "height" in size and "width" in size:
            spec.size = [int(size["height"]), int(size["width"])]
        elif "shortest_edge" in size:
            spec.short_side = int(size["shortest_edge"])
    if spec.multiple_of == 1 and pc.get("ensure_multiple_of"):
        spec.multiple_of = int(pc["ensure_multiple_of"])
    if spec.keep_aspect_ratio is None:
        spec.keep_aspect_ratio = bool(pc.get("keep_aspect_ratio", False))
    if spec.rescale_factor is None:
        spec.rescale_factor = float(pc.get("rescale_factor", 1 / 255)) \
            if pc.get("do_rescale", True) else 1.0
    if "resample" in pc:
        if int(pc["resample"]) not in _RESAMPLE:
            raise ConfigError(f"{f}: resample {pc['resample']} (PIL's id) has no equivalent "
                              f"here; one of {_RESAMPLE} (nearest, bilinear, bicubic)")
        spec.interpolation = _RESAMPLE[int(pc["resample"])]
    if spec.backend is None:
        spec.backend = "transformers"
    spec.__post_init__()
    return spec
