"""A depth teacher exported to ONNX (the common way Depth Anything models are deployed),
run with ONNX Runtime; the first input takes (B, 3, h, w) float32, the first output (or
``output``) is the raw depth. ``threads`` caps ONNX Runtime's threads (all cores unset)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from distill.config import ConfigError
from distill.data.framestore import Frame
from distill.teachers.base import TeacherInput, check_kind, output_to_frame, preprocess


class OnnxTeacher:
    needs: tuple[str, ...] = ()

    def __init__(self, path: str | Path, kind: str, spec: TeacherInput | None = None,
                 output: str | None = None, providers: list[Any] | None = None,
                 name: str | None = None, threads: int | None = None):
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"teacher.path={self.path}: ONNX file is missing")
        self.kind = check_kind(kind, "teacher.kind")
        self.spec = spec or TeacherInput()
        opts = ort.SessionOptions()
        if threads:   # several processes on one machine share its cores
            opts.intra_op_num_threads = int(threads)
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=providers or [
                "CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 - onnxruntime raises its own types
            raise ConfigError(f"{self.path}: ONNX Runtime cannot load it ({e})") from e
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        fixed = [d for d in inp.shape[2:4] if isinstance(d, int)]
        if self.spec.size is None and len(fixed) == 2:
            self.spec.size = [int(d) for d in inp.shape[2:4]]   # a fixed-size export
        names = [o.name for o in self.session.get_outputs()]
        if output is not None and output not in names:
            raise ConfigError(f"{self.path}: no output {output!r}; outputs are {names}")
        self.output = output or names[0]
        self.fixed_batch = inp.shape[0] if isinstance(inp.shape[0], int) else None
        self.name = name or self.path.stem

    def predict(self, rgb: np.ndarray, frames: list[Frame] | None = None) -> np.ndarray:
        x = preprocess(rgb, self.spec)
        step = self.fixed_batch or len(x)
        out = [self.session.run([self.output], {self.input_name: x[i:i + step]})[0]
               for i in range(0, len(x), step)]
        return output_to_frame(np.concatenate(out), rgb.shape[1], rgb.shape[2], self.spec,
                               str(self.path))
