"""A Hugging Face ``transformers`` depth model (Depth Anything, DPT, ...) from a local
folder (``save_pretrained`` output); nothing is downloaded (``local_files_only``).
Needs the optional extra: ``pip install bootstrap-distill[teachers]``.

Input size and normalisation come from the teacher config; where it leaves them unset,
from the folder's ``preprocessor_config.json`` (``image_mean``, ``image_std``, ``size``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from distill.config import ConfigError
from distill.data.framestore import Frame
from distill.teachers.base import TeacherInput, check_kind, preprocess, to_frame_size


def _from_preprocessor(folder: Path, spec: TeacherInput, set_norm: bool) -> TeacherInput:
    f = folder / "preprocessor_config.json"
    if not f.is_file():
        return spec
    pc = json.loads(f.read_text())
    if set_norm and pc.get("image_mean") and pc.get("image_std"):
        spec.mean, spec.std = list(pc["image_mean"]), list(pc["image_std"])
    size = pc.get("size") or {}
    if spec.size is None and spec.short_side is None:
        if "height" in size and "width" in size:
            spec.size = [int(size["height"]), int(size["width"])]
        elif "shortest_edge" in size:
            spec.short_side = int(size["shortest_edge"])
    if spec.multiple_of == 1 and pc.get("ensure_multiple_of"):
        spec.multiple_of = int(pc["ensure_multiple_of"])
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
        return to_frame_size(out.float().cpu().numpy(), rgb.shape[1], rgb.shape[2],
                             str(self.path))
