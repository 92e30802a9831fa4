"""A Hugging Face ``transformers`` depth model (Depth Anything, DPT, ...) from a local
folder (``save_pretrained`` output); nothing is downloaded (``local_files_only``).
Needs the optional extra: ``pip install bootstrap-distill[teachers]``.

Input size and normalisation come from the teacher config; where it leaves them unset
(``from_preprocessor``), from the folder's ``preprocessor_config.json``, read whole as
transformers' ``DPTImageProcessor`` (the processor of DPT and Depth Anything) applies it:
``do_resize``/``size``, ``keep_aspect_ratio``, ``ensure_multiple_of``, ``resample``,
``do_rescale``/``rescale_factor``, ``do_normalize``/``image_mean``/``image_std``, with its
torchvision resampling in and ``post_process_depth_estimation``'s bicubic out
(``teacher.input.backend=transformers``). Another processor type, or ``do_pad``, is refused
with the fields to set by hand instead.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from distill.config import ConfigError
from distill.data.framestore import Frame
from distill.teachers.base import TeacherInput, check_kind, output_to_frame, preprocess

# preprocessor_config.json's ``resample`` (PIL's ids) -> teacher.input.interpolation
_RESAMPLE = {0: "nearest", 2: "linear", 3: "cubic"}
_PROCESSORS = ("DPTImageProcessor", "DPTImageProcessorFast", "DPTImageProcessorPil")


def _from_preprocessor(folder: Path, spec: TeacherInput, set_norm: bool) -> TeacherInput:
    f = folder / "preprocessor_config.json"
    if not f.is_file():
        return spec
    try:
        pc = json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"{f}: not valid JSON ({e})") from e
    kind = pc.get("image_processor_type")
    if kind is not None and kind not in _PROCESSORS:
        raise ConfigError(f"{f}: image_processor_type {kind!r} is not one this loader reads "
                          f"({', '.join(_PROCESSORS)}); set teacher.input (size, "
                          f"keep_aspect_ratio, multiple_of, mean, std) by hand and "
                          f"teacher.from_preprocessor=false")
    if pc.get("do_pad"):
        raise ConfigError(f"{f}: do_pad=true (padding to size_divisor) is not supported; set "
                          f"teacher.input by hand and teacher.from_preprocessor=false")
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


class HFTeacher:
    needs: tuple[str, ...] = ()

    def __init__(self, path: str | Path, kind: str, spec: TeacherInput | None = None,
                 device: str = "cpu", name: str | None = None, from_preprocessor: bool = True):
        try:
            import torch
            from transformers import AutoModelForDepthEstimation
        except ImportError as e:
            raise ConfigError("teacher=hf needs the transformers package: pip install "
                              "'bootstrap-distill[teachers]'") from e
        self.path = Path(path)
        if not (self.path / "config.json").is_file():
            raise ConfigError(f"teacher.path={self.path}: not a saved transformers model "
                              f"(no config.json)")
        self.kind = check_kind(kind, "teacher.kind")
        spec = spec or TeacherInput()
        self.spec = _from_preprocessor(self.path, spec, from_preprocessor) \
            if from_preprocessor else spec
        try:
            self.model = AutoModelForDepthEstimation.from_pretrained(
                str(self.path), local_files_only=True)
        except (OSError, ValueError) as e:
            raise ConfigError(f"{self.path}: cannot load the depth model ({e})") from e
        self.torch = torch
        self.device = torch.device(device)
        self.model.to(self.device).eval()
        self.name = name or self.path.name

    def predict(self, rgb: np.ndarray, frames: list[Frame] | None = None) -> np.ndarray:
        x = self.torch.from_numpy(preprocess(rgb, self.spec)).to(self.device)
        with self.torch.no_grad():
            out = self.model(pixel_values=x).predicted_depth
        return output_to_frame(out.float().cpu().numpy(), rgb.shape[1], rgb.shape[2],
                               self.spec, str(self.path))
