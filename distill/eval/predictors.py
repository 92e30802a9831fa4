"""What ``distill eval`` measures: one interface over checkpoints, export bundles, saved
predictions and the teacher.

A predictor maps a dataset batch (:mod:`distill.data.dataset` keys: ``image`` ImageNet-
normalised at the evaluation size, ``id``, ``teacher`` ...) to a :class:`Prediction`:
depth in metres (B, 1, H, W) and, when the source has a segmentation head, class logits or
labels. ``input_size`` (H, W) is the size the source needs (a checkpoint's training size,
an export's fixed input), or None when any size goes.

- :class:`CheckpointPredictor`: a training checkpoint (EMA weights when it holds them).
- :class:`OnnxPredictor`: an export bundle folder (``model.onnx`` + ``manifest.json``) or
  an ``.onnx`` file, run with ONNX Runtime on the CPU, so deployed artifacts are measured
  the same way as checkpoints.
- :class:`SavedPredictor`: a folder of saved predictions ``<seq>/NNNNNN.npy`` (metres, any
  size; bilinearly resized) and optional ``<seq>/NNNNNN.seg.png`` labels.
- :class:`TeacherPredictor`: the frame store's own teacher labels, brought to metres by the
  dataset's hybrid alignment against the ToF (the bootstrap); frames whose alignment failed
  have no prediction and are counted as skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
import torch
import yaml

from distill.config import ConfigError, as_size
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD


@dataclass
class Prediction:
    depth: np.ndarray                 # (B, 1, H, W) float32 metres, <= 0 = no prediction
    seg: np.ndarray | None = None     # (B, C, H, W) logits or (B, H, W) labels


class Predictor(Protocol):
    name: str
    input_size: tuple[int, int] | None

    def predict(self, batch: dict[str, Any]) -> Prediction: ...

    def describe(self) -> dict[str, Any]: ...


class CheckpointPredictor:
    """A student from a training checkpoint; ``weights`` auto = EMA if saved, else model."""

    def __init__(self, path: str | Path, device: str = "cpu", weights: str = "auto"):
        from distill.models.checkpoint import load_student

        self.path = Path(path)
        loaded = load_student(self.path, device, weights)
        self.config, self.student, self.weights = loaded.config, loaded.student, loaded.weights
        self.device, self.step, self.input_size = loaded.device, loaded.step, loaded.input_size
        self.name = f"{self.path.parent.parent.name}/{self.path.name}" \
            if self.path.parent.name == "checkpoints" else self.path.name

    @torch.no_grad()
    def predict(self, batch: dict[str, Any]) -> Prediction:
        out = self.student(batch["image"].to(self.device))
        return Prediction(out.depth.float().cpu().numpy(),
                          out.seg_logits.float().cpu().numpy())

    def describe(self) -> dict[str, Any]:
        return {"kind": "checkpoint", "path": str(self.path), "weights": self.weights,
                "step": self.step, "backbone": str(self.config.model.backbone),
                "phase": self.config.get("phase"), "summary": self.config.get("summary")}


class OnnxPredictor:
    """An exported model through ONNX Runtime (CPU). The bundle's ``manifest.json`` gives
    the input size, normalisation and output names; a bare ``.onnx`` file is read with
    ImageNet normalisation, its declared input size and outputs ``depth``/``seg_logits``."""

    def __init__(self, path: str | Path, providers: list[str] | None = None):
        import onnxruntime as ort

        from distill.runtime.backend import read_spec  # the runtime's manifest reader

        path = Path(path)
        if path.is_dir() and not (path / "model.onnx").is_file():
            raise ConfigError(f"{path / 'model.onnx'}: ONNX model file is missing (expected "
                              f"an export bundle folder with model.onnx, or an .onnx file)")
        try:
            spec = read_spec(path)
        except ValueError as e:
            raise ConfigError(str(e)) from e
        model = spec.model
        if not model.is_file():
            raise ConfigError(f"{model}: ONNX model file is missing (expected an export "
                              f"bundle folder with model.onnx, or an .onnx file)")
        if spec.kind != "metric_depth":
            raise ConfigError(f"{model}: depth output kind {spec.kind!r}; distill eval "
                              f"measures metric depth exports (use the runtime for relative "
                              f"models)")
        self.path = model
        try:
            self.session = ort.InferenceSession(str(model), providers=providers or [
                "CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 - onnxruntime raises its own exception types
            raise ConfigError(f"{model}: ONNX Runtime cannot load it ({e})") from e
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        self.fixed_batch = inp.shape[0] if isinstance(inp.shape[0], int) else None
        size = spec.input.size if spec.input.size != (0, 0) else None
        if size is None and all(isinstance(d, int) for d in inp.shape[2:4]):
            size = inp.shape[2:4]
        self.input_size = as_size(size, f"{model}: input size")
        self.mean = np.asarray(spec.input.mean, np.float32).reshape(1, 3, 1, 1)
        self.std = np.asarray(spec.input.std, np.float32).reshape(1, 3, 1, 1)
        names = [o.name for o in self.session.get_outputs()]
        self.depth_name = "depth" if "depth" in names else names[0]
        self.seg_name = "seg_logits" if "seg_logits" in names else None
        manifest = spec.extra if spec.source.endswith("manifest.json") else {}
        self.name = path.name
        self.manifest = manifest

    def predict(self, batch: dict[str, Any]) -> Prediction:
        img = batch["image"].float().numpy()
        # the dataset normalises with ImageNet statistics; re-normalise if the model differs
        mean = np.asarray(IMAGENET_MEAN, np.float32).reshape(1, 3, 1, 1)
        std = np.asarray(IMAGENET_STD, np.float32).reshape(1, 3, 1, 1)
        x = ((img * std + mean) - self.mean) / self.std
        wanted = [self.depth_name] + ([self.seg_name] if self.seg_name else [])
        x = x.astype(np.float32)
        # a model exported with a fixed batch size runs in chunks of that size
        step = self.fixed_batch or len(x)
        parts = [self.session.run(wanted, {self.input_name: x[i:i + step]})
                 for i in range(0, len(x), step)]
        depth = np.concatenate([np.asarray(p[0], np.float32) for p in parts])
        if depth.ndim == 3:
            depth = depth[:, None]
        seg = np.concatenate([np.asarray(p[1], np.float32) for p in parts]) \
            if self.seg_name else None
        return Prediction(depth, seg)

    def describe(self) -> dict[str, Any]:
        return {"kind": "onnx", "path": str(self.path),
                "source_checkpoint": self.manifest.get("source_checkpoint"),
                "recipe": self.manifest.get("recipe")}


class SavedPredictor:
    """Predictions saved as files: ``<root>/<seq>/NNNNNN.npy`` depth in metres (float16 or
    float32, (H, W)), optional ``<seq>/NNNNNN.seg.png`` labels. ``predictions.yaml`` may
    give ``name``. A frame without a file has no prediction (counted as skipped)."""

    input_size = None

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise ConfigError(f"predictions={self.root}: folder is missing")
        meta = {}
        if (self.root / "predictions.yaml").is_file():
            meta = yaml.safe_load((self.root / "predictions.yaml").read_text()) or {}
        self.name = str(meta.get("name", self.root.name))
        self.missing = 0

    def _one(self, frame_id: str, hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray | None]:
        seq, idx = frame_id.rsplit("/", 1)
        f = self.root / seq / f"{idx}.npy"
        if not f.is_file():
            self.missing += 1
            return np.zeros(hw, np.float32), None
        try:
            d = np.load(f, allow_pickle=False).astype(np.float32)
        except (OSError, ValueError) as e:
            raise ConfigError(f"{f}: not a readable .npy depth map ({e})") from e
        if d.ndim == 3 and d.shape[0] == 1:
            d = d[0]
        if d.ndim != 2:
            raise ConfigError(f"{f}: expected an (H, W) depth map in metres, got {d.shape}")
        if d.shape != hw:
            d = cv2.resize(d, (hw[1], hw[0]), interpolation=cv2.INTER_LINEAR)
        seg = None
        s = self.root / seq / f"{idx}.seg.png"
        if s.is_file():
            seg = cv2.imread(str(s), cv2.IMREAD_UNCHANGED)
            if seg is None or seg.ndim != 2:
                raise ConfigError(f"{s}: expected a single-channel uint8 label image")
            if seg.shape != hw:
                seg = cv2.resize(seg, (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST)
        return d, seg

    def predict(self, batch: dict[str, Any]) -> Prediction:
        hw = tuple(batch["image"].shape[-2:])
        items = [self._one(i, hw) for i in batch["id"]]
        depth = np.stack([d for d, _ in items])[:, None]
        segs = [s for _, s in items]
        seg = None
        if any(s is not None for s in segs):  # a frame without labels is left out (255)
            seg = np.stack([s if s is not None else np.full(hw, 255, np.uint8)
                            for s in segs]).astype(np.int64)
        return Prediction(depth, seg)

    def describe(self) -> dict[str, Any]:
        return {"kind": "predictions", "path": str(self.root), "missing_files": self.missing}


class TeacherPredictor:
    """The store's teacher labels in metres (aligned to the ToF per frame by the dataset)."""

    input_size = None
    name = "teacher"

    def __init__(self) -> None:
        self.unaligned = 0

    def predict(self, batch: dict[str, Any]) -> Prediction:
        has = batch["has_teacher"].view(-1).bool()
        self.unaligned += int((~has).sum())
        depth = batch["teacher"].float() * has.view(-1, 1, 1, 1)
        return Prediction(depth.numpy(), None)

    def describe(self) -> dict[str, Any]:
        return {"kind": "teacher", "unaligned_frames": self.unaligned,
                "alignment": "per-frame against the ToF (dataset.hybrid)"}


def build_predictor(checkpoint: str | None = None, bundle: str | None = None,
                    predictions: str | None = None, teacher: bool = False,
                    device: str = "cpu", weights: str = "auto") -> Predictor:
    """Exactly one source: a checkpoint, an export bundle / .onnx, a predictions folder or
    the teacher."""
    given = [n for n, v in (("checkpoint", checkpoint), ("bundle", bundle),
                            ("predictions", predictions), ("teacher_labels", teacher)) if v]
    if len(given) != 1:
        raise ConfigError(f"give exactly one of checkpoint=, bundle=, predictions=, "
                          f"teacher_labels=true (got {given or 'none'})")
    if checkpoint:
        return CheckpointPredictor(checkpoint, device, weights)
    if bundle:
        return OnnxPredictor(bundle)
    if predictions:
        return SavedPredictor(predictions)
    return TeacherPredictor()
