"""Depth inference backends for the runtime: an RGB frame in, raw depth (and classes) out.

- :class:`OnnxBackend`: ONNX Runtime (CPU, CUDA or TensorRT execution providers). It
  configures itself from an export bundle's ``manifest.json`` (input size, mean/std, output
  names, depth kind), or, for a foreign model such as a Depth Anything ONNX export, from a
  small YAML: ``{model: da3.onnx, input: {size: [H, W], mean: [...], std: [...]},
  output: {name: null, kind: relative_disparity}}``. The ``input`` section takes the
  teachers' keys too (``keep_aspect_ratio``, ``multiple_of``, ``short_side``,
  ``rescale_factor``, ``interpolation``, ``backend``; :class:`~distill.runtime.network_input.
  NetworkInput`), or ``preprocessor: preprocessor_config.json`` to read a transformers
  processor whole: the input size then follows each frame, as the model's own pipeline
  sizes it, for an export with dynamic height and width.
- :class:`TorchBackend`: a training checkpoint (needs torch; optional import).
- :class:`TensorRTBackend`: a serialised engine (needs tensorrt; optional import).
- ``None``: no network (LiDAR / sensor-only configurations).

``infer(rgb)`` returns a :class:`Inference` at the network's output size; the pipeline
resizes it to the depth grid.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from distill.core.errors import InputError
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.runtime.network_input import (
    NetworkInput,
    from_preprocessor,
    output_to_frame,
    preprocess,
)

KINDS = ("metric_depth", "relative_depth", "relative_disparity")


@dataclass
class Inference:
    depth: np.ndarray                  # (h, w) float32 raw output
    kind: str                          # metric_depth | relative_depth | relative_disparity
    labels: np.ndarray | None = None   # (h, w) uint8 class ids when the model segments
    seconds: float = 0.0
    log_b: np.ndarray | None = None    # (h, w) log expected |depth error| (m), when the
                                       # model has an uncertainty head (output ``log_b``)


@dataclass
class ModelInput(NetworkInput):
    """The model YAML's ``input`` section (its errors name ``input.*``)."""

    where = "input"


# the model YAML's input keys beyond size, mean and std: the teachers' preprocessing
NETWORK_KEYS = ("short_side", "multiple_of", "interpolation", "keep_aspect_ratio",
                "rescale_factor", "backend", "preprocessor")


@dataclass
class InputSpec:
    size: tuple[int, int]
    mean: tuple[float, ...] = IMAGENET_MEAN
    std: tuple[float, ...] = IMAGENET_STD
    network: NetworkInput | None = None   # an upstream model's own preprocessing (the YAML's
                                          # NETWORK_KEYS): sizes follow the frame

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (1, 3, h, w) float32 normalised."""
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise InputError(f"rgb must be (H, W, 3), got {rgb.shape}")
        if self.network is not None:
            return preprocess(np.ascontiguousarray(rgb, np.uint8)[None], self.network)
        h, w = self.size
        x = rgb if rgb.shape[:2] == (h, w) else cv2.resize(rgb, (w, h),
                                                           interpolation=cv2.INTER_AREA)
        x = (x.astype(np.float32) / 255.0 - np.asarray(self.mean, np.float32)) / \
            np.asarray(self.std, np.float32)
        return np.ascontiguousarray(x.transpose(2, 0, 1)[None])


@dataclass
class ModelSpec:
    """What a backend needs to know about a model (from a manifest or a foreign YAML)."""

    model: Path
    input: InputSpec
    depth_output: str | None = None
    seg_output: str | None = None
    kind: str = "metric_depth"
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def read_yaml(path: str | Path, what: str, error: type[InputError] = InputError
              ) -> dict[str, Any]:
    """The mapping in a YAML file (``what``: the kind of file, for the errors); a missing
    file, invalid YAML or another kind of document is an ``error`` (an :class:`InputError`
    subclass: MapError, ConfigError, ...) naming it."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: {what} not found")
    try:
        y = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        raise error(f"{p}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(y, dict):
        raise error(f"{p}: expected a mapping, got {type(y).__name__}")
    return y


def read_spec(path: str | Path) -> ModelSpec:
    """A bundle folder (manifest.json), a foreign-model YAML, or a bare .onnx (ImageNet
    normalisation, the graph's input size, metric depth)."""
    p = Path(path)
    if p.is_dir():
        mf = p / "manifest.json"
        if not mf.is_file():
            if (p / "model.onnx").is_file():   # a folder with the model only: as a bare .onnx
                return ModelSpec(p / "model.onnx", InputSpec((0, 0)), source=str(p))
            raise InputError(f"{p}: not an export bundle (no manifest.json and no model.onnx)")
        try:
            m = json.loads(mf.read_text())
        except json.JSONDecodeError as e:
            raise InputError(f"{mf}: not valid JSON ({e})") from e
        inp = m.get("input") or {}
        size = tuple(inp["size"]) if inp.get("size") else (0, 0)
        kind = ((m.get("outputs") or {}).get("depth") or {}).get("kind", "metric_depth")
        return ModelSpec(p / "model.onnx", InputSpec(size, tuple(inp.get("mean", IMAGENET_MEAN)),
                                                     tuple(inp.get("std", IMAGENET_STD))),
                         "depth", "seg_logits", kind, str(mf), m)
    if p.suffix in (".yaml", ".yml"):
        y = read_yaml(p, "model YAML")
        for key in ("model", "input"):
            if key not in y:
                raise InputError(f"{p}: missing '{key}' (model file and input size)")
        inp = y["input"]
        if not isinstance(inp, dict):
            raise InputError(f"{p}: input must be a mapping (size, mean, std, ...)")
        known = {f.name for f in fields(ModelInput)} | {"preprocessor"}
        if set(inp) - known:
            raise InputError(f"{p}: input has unknown keys {sorted(set(inp) - known)}; "
                             f"expected some of {sorted(known)}")
        network = _network_input(p, inp) if any(k in inp for k in NETWORK_KEYS) else None
        if "size" not in inp and network is None:
            raise InputError(f"{p}: input.size [H, W] is required (or the preprocessing's "
                             f"keys: {', '.join(NETWORK_KEYS)})")
        out = y.get("output") or {}
        kind = out.get("kind", "relative_disparity")
        if kind not in KINDS:
            raise InputError(f"{p}: output.kind must be one of {KINDS}, got {kind!r}")
        model = (p.parent / y["model"]) if not Path(y["model"]).is_absolute() else \
            Path(y["model"])
        if network is not None:
            spec_in = InputSpec((0, 0), tuple(network.mean), tuple(network.std), network)
        else:
            spec_in = InputSpec(tuple(inp["size"]), tuple(inp.get("mean", IMAGENET_MEAN)),
                                tuple(inp.get("std", IMAGENET_STD)))
        return ModelSpec(model, spec_in, out.get("name"), out.get("seg_name"), kind, str(p), y)
    if p.suffix == ".onnx":
        return ModelSpec(p, InputSpec((0, 0)), None, None, "metric_depth", str(p))
    raise InputError(f"{p}: expected an export bundle folder, a model YAML or an .onnx file")


def _network_input(path: Path, inp: dict[str, Any]) -> NetworkInput:
    """The model YAML's ``input`` with the teachers' keys as a :class:`ModelInput`;
    ``preprocessor`` (a transformers ``preprocessor_config.json``, or the folder holding
    it, relative to the YAML) fills what the section leaves unset."""
    keys = dict(inp)
    pre = keys.pop("preprocessor", None)
    try:
        spec = ModelInput(**keys)
    except TypeError as e:
        raise InputError(f"{path}: input: {e}") from None
    except InputError as e:
        raise InputError(f"{path}: {e}") from None
    if pre is not None:
        where = Path(pre) if Path(pre).is_absolute() else path.parent / pre
        try:
            spec = from_preprocessor(where, spec, "mean" not in keys and "std" not in keys)
        except InputError as e:
            raise InputError(f"{path}: input.preprocessor: {e}") from None
    return spec


def ort_session(model: Path, providers: list[str] | None = None, threads: int | None = None):
    """An ONNX Runtime session for ``model`` (CPU unless ``providers`` says otherwise); a
    missing file is an :class:`InputError` naming it."""
    import onnxruntime as ort

    if not Path(model).is_file():
        raise InputError(f"{model}: model file is missing")
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    if threads:
        opts.intra_op_num_threads = int(threads)
    return ort.InferenceSession(str(model), opts,
                                providers=providers or ["CPUExecutionProvider"])


class OnnxBackend:
    name = "onnxruntime"

    @property
    def kind(self) -> str:
        """The model's output kind (the pipeline calibrates accordingly)."""
        return self.spec.kind

    def __init__(self, path: str | Path, providers: list[str] | None = None,
                 threads: int | None = None):
        self.spec = read_spec(path)
        self.session = ort_session(self.spec.model, providers, threads)
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        fixed = all(isinstance(d, int) for d in inp.shape[2:4])
        self.fixed_size = tuple(int(d) for d in inp.shape[2:4]) if fixed else None
        if self.spec.input.size == (0, 0) and self.spec.input.network is None:
            if not fixed:
                raise InputError(f"{self.spec.model}: dynamic input size; give it in a YAML "
                                 f"(input.size, or the model's own preprocessing: "
                                 f"input.keep_aspect_ratio / multiple_of / preprocessor)")
            self.spec.input.size = self.fixed_size
        names = [o.name for o in self.session.get_outputs()]
        self.depth_name = self.spec.depth_output or ("depth" if "depth" in names else names[0])
        self.seg_name = self.spec.seg_output if self.spec.seg_output in names else None
        self.log_b_name = "log_b" if "log_b" in names else None

    def infer(self, rgb: np.ndarray) -> Inference:
        t0 = time.perf_counter()
        wanted = [self.depth_name] + [n for n in (self.seg_name, self.log_b_name) if n]
        x = self.spec.input.prepare(rgb)
        if self.fixed_size is not None and tuple(x.shape[-2:]) != self.fixed_size:
            raise InputError(f"{self.spec.source}: the preprocessing gives a "
                             f"{x.shape[-2]}x{x.shape[-1]} input for a {rgb.shape[0]}x"
                             f"{rgb.shape[1]} frame, and {self.spec.model} takes only "
                             f"{self.fixed_size[0]}x{self.fixed_size[1]} (export it with "
                             f"dynamic height and width, or set input.size)")
        out = dict(zip(wanted, self.session.run(wanted, {self.input_name: x}), strict=True))
        d = out[self.depth_name]
        depth = np.asarray(d, np.float32).reshape(d.shape[-2:])
        net = self.spec.input.network
        if net is not None and net.backend == "transformers":
            # transformers' post_process_depth_estimation: bicubic back to the frame
            depth = output_to_frame(depth[None], rgb.shape[0], rgb.shape[1], net,
                                    self.spec.source)[0]
        labels = np.asarray(out[self.seg_name])[0].argmax(0).astype(np.uint8) \
            if self.seg_name else None
        log_b = None if self.log_b_name is None else \
            np.asarray(out[self.log_b_name], np.float32).reshape(d.shape[-2:])
        return Inference(depth, self.spec.kind, labels, time.perf_counter() - t0, log_b)


class TorchBackend:
    """A training checkpoint run with PyTorch (optional: needs torch and the models)."""

    name = "pytorch"
    kind = "metric_depth"   # our students predict metres

    def __init__(self, checkpoint: str | Path, device: str = "cpu"):
        try:
            import torch

            from distill.models.checkpoint import load_student
        except ImportError as e:
            raise InputError("backend=torch needs PyTorch and the training extras") from e
        self.torch = torch
        self.loaded = load_student(checkpoint, device)
        if self.loaded.input_size is None:
            raise InputError(f"{checkpoint}: no input size in its config")
        self.input = InputSpec(self.loaded.input_size)

    def infer(self, rgb: np.ndarray) -> Inference:
        t0 = time.perf_counter()
        with self.torch.no_grad():
            out = self.loaded.student(self.torch.from_numpy(self.input.prepare(rgb)).to(
                self.loaded.device))
        log_b = getattr(out, "log_b", None)
        return Inference(out.depth[0, 0].float().cpu().numpy(), "metric_depth",
                         out.seg_logits[0].argmax(0).byte().cpu().numpy(),
                         time.perf_counter() - t0,
                         None if log_b is None else log_b[0, 0].float().cpu().numpy())


class TensorRTBackend:
    """A TensorRT engine built from a bundle (optional: needs tensorrt and a GPU)."""

    name = "tensorrt"

    @property
    def kind(self) -> str:
        return self.spec.kind

    def __init__(self, bundle: str | Path):
        from distill.runtime.tensorrt_runner import EngineRunner

        self.spec = read_spec(bundle)
        engine = Path(bundle) / "model.engine"
        if not engine.is_file():
            raise InputError(f"{engine}: no engine in the bundle (build it on the robot, "
                             f"see its README.md)")
        self.runner = EngineRunner(engine)

    def infer(self, rgb: np.ndarray) -> Inference:
        t0 = time.perf_counter()
        names = ["depth", "seg_logits"] + (
            ["log_b"] if "log_b" in (self.spec.extra.get("outputs") or {}) else [])
        out = self.runner.run(names, {"image": self.spec.input.prepare(rgb)})
        return Inference(out[0][0, 0], self.spec.kind, out[1][0].argmax(0).astype(np.uint8),
                         time.perf_counter() - t0, out[2][0, 0] if len(out) > 2 else None)


def build_backend(kind: str | None, path: str | None = None, **kw: Any):
    """``onnx`` (bundle / YAML / .onnx), ``torch`` (checkpoint), ``tensorrt`` (bundle) or
    ``none``."""
    if kind in (None, "none"):
        return None
    if kind not in ("onnx", "torch", "tensorrt"):
        raise InputError(f"backend.kind={kind}: one of onnx, torch, tensorrt or none")
    if not path:
        raise InputError(f"backend.kind={kind}: give the model's path (backend.path=...)")
    if kind == "onnx":
        return OnnxBackend(path, kw.get("providers"), kw.get("threads"))
    if kind == "torch":
        return TorchBackend(path, kw.get("device", "cpu"))
    return TensorRTBackend(path)
