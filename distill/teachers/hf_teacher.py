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

from pathlib import Path

import numpy as np

from distill.config import ConfigError
from distill.data.framestore import Frame
from distill.runtime.network_input import from_preprocessor as read_preprocessor
from distill.teachers.base import TeacherInput, check_kind, output_to_frame, preprocess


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
        self.spec = read_preprocessor(self.path, spec, from_preprocessor) \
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
