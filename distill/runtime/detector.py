"""An ONNX object detector for the runtime's class-aware inflation (the paper's stack P2).

The detector runs through ONNX Runtime like the depth backends. A small YAML says what the
exported model is::

    model: yolov8n.onnx          # relative to the YAML
    input: {size: [640, 640], mean: [0, 0, 0], std: [1, 1, 1]}   # RGB / 255, then this
    resize: letterbox            # letterbox: ultralytics' (the long side scaled, centred,
    pad_value: 114               #   grey padding; boxes mapped back through it); stretch
                                 #   (the default without the key): both sides to size
    layout: yolov8               # yolov8: (1, 4 + C, N) cx, cy, w, h, C class scores
                                 # yolov5: (1, N, 5 + C) cx, cy, w, h, objectness, C scores
                                 # nms: (1, N, 6) x0, y0, x1, y1, score, class id (an
                                 #   export with nms=True: suppression already done)
    classes: [person, bicycle, ..., chair, ...]   # the detector's class names, by id; left
                                 # out: the export's own metadata ('names', as ultralytics
                                 # writes it)
    class_map: {person: person, chair: furniture, dining table: furniture}
    score_threshold: 0.25
    iou_threshold: 0.45          # non-maximum suppression, per class
    max_detections: 100

Boxes come in the model's input pixels and are mapped back to the image: through the
letterbox as ultralytics' ``LetterBox`` and ``scale_boxes`` do (``r = min(H / h, W / w)``,
each side ``round(side * r)``, the padding split ``round(d / 2 -+ 0.1)``), or by the
stretch. Detector classes
missing from ``class_map`` are dropped. :func:`boxes_to_labels` paints the boxes onto a
label grid (255: none) in the paper's priority, person > glass > furniture > wall, so the
runtime can use them as ``RuntimeFrame.labels``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from distill.core.classes import CLASS_ID, IGNORE_INDEX, check_class_names
from distill.core.errors import InputError
from distill.runtime.backend import InputSpec, ort_session, read_yaml

LAYOUTS = ("yolov8", "yolov5", "nms")
RESIZES = ("stretch", "letterbox")
# who wins where boxes overlap: the paper's class-aware order, the most important last
PRIORITY = ("other", "floor", "wall", "furniture", "glass", "person")


@dataclass
class DetectorSpec:
    model: Path
    input: InputSpec
    classes: list[str]
    class_map: dict[str, str]
    layout: str = "yolov8"
    score_threshold: float = 0.25
    iou_threshold: float = 0.45
    max_detections: int = 100
    source: str = ""
    resize: str = "stretch"
    pad_value: int = 114


@dataclass
class Detections:
    """Boxes in the image's pixels (x0, y0, x1, y1), their scores and our class ids."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.scores)


def read_detector_spec(path: str | Path) -> DetectorSpec:
    """The detector's YAML; every missing or wrong field is named with the file."""
    p = Path(path)
    y = read_yaml(p, "detector YAML")
    known = {"model", "input", "layout", "classes", "class_map", "score_threshold",
             "iou_threshold", "max_detections", "resize", "pad_value"}
    unknown = sorted(set(y) - known)
    if unknown:
        raise InputError(f"{p}: unknown keys {unknown}; known keys are {sorted(known)}")
    for key in ("model", "input", "class_map"):
        if key not in y:
            raise InputError(f"{p}: '{key}' is required")
    inp = y["input"] or {}
    if "size" not in inp:
        raise InputError(f"{p}: input.size [H, W] is required")
    layout = str(y.get("layout", "yolov8"))
    if layout not in LAYOUTS:
        raise InputError(f"{p}: layout {layout!r}: one of {list(LAYOUTS)}")
    resize = str(y.get("resize", "stretch"))
    if resize not in RESIZES:
        raise InputError(f"{p}: resize {resize!r}: one of {list(RESIZES)}")
    model = Path(y["model"])
    model = model if model.is_absolute() else p.parent / model
    if y.get("classes") is not None:
        classes = [str(c) for c in y["classes"]]
    else:
        classes = metadata_names(model, p)
    cmap = {str(k): str(v) for k, v in (y["class_map"] or {}).items()}
    check_class_names(cmap.values(), f"{p}: class_map values")
    not_theirs = sorted(k for k in cmap if k not in classes)
    if not_theirs:
        raise InputError(f"{p}: class_map names {not_theirs}, which are not in classes")
    spec = DetectorSpec(model, InputSpec(tuple(int(v) for v in inp["size"]),
                                         tuple(inp.get("mean", (0.0, 0.0, 0.0))),
                                         tuple(inp.get("std", (1.0, 1.0, 1.0)))),
                        classes, cmap, layout, float(y.get("score_threshold", 0.25)),
                        float(y.get("iou_threshold", 0.45)), int(y.get("max_detections", 100)),
                        str(p), resize, int(y.get("pad_value", 114)))
    if not 0.0 <= spec.score_threshold <= 1.0 or not 0.0 < spec.iou_threshold <= 1.0:
        raise InputError(f"{p}: score_threshold in [0, 1] and iou_threshold in (0, 1] are "
                         f"expected, got {spec.score_threshold} and {spec.iou_threshold}")
    return spec


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) IoU of boxes x0, y0, x1, y1."""
    a, b = np.asarray(a, np.float32).reshape(-1, 4), np.asarray(b, np.float32).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression (``boxes`` x0, y0, x1, y1), best
    first."""
    order = np.argsort(-scores, kind="stable")
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1],
                                                                 0, None)
    keep = []
    while len(order):
        i = order[0]
        keep.append(i)
        rest = order[1:]
        x0 = np.maximum(boxes[i, 0], boxes[rest, 0])
        y0 = np.maximum(boxes[i, 1], boxes[rest, 1])
        x1 = np.minimum(boxes[i, 2], boxes[rest, 2])
        y1 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
        union = area[i] + area[rest] - inter
        order = rest[inter <= iou * np.maximum(union, 1e-12)]
    return np.asarray(keep, np.int64)


def metadata_names(model: Path, where: Path) -> list[str]:
    """The class names an export carries in its metadata (ultralytics writes ``names`` as
    ``{0: 'person', 1: 'bicycle', ...}``)."""
    import ast

    import onnx

    try:
        meta = {p.key: p.value for p in onnx.load(str(model), load_external_data=False)
                .metadata_props}
    except (OSError, onnx.onnx_cpp2py_export.checker.ValidationError) as e:   # type: ignore
        raise InputError(f"{where}: 'classes' is not given and {model} cannot be read for "
                         f"its metadata ({e})") from e
    if "names" not in meta:
        raise InputError(f"{where}: 'classes' is not given and {model} has no 'names' in its "
                         f"metadata; list the detector's classes by id")
    try:
        names = ast.literal_eval(meta["names"])
    except (ValueError, SyntaxError) as e:
        raise InputError(f"{model}: metadata 'names' is not a dict or list ({e})") from e
    if isinstance(names, dict):
        return [str(names[k]) for k in sorted(names)]
    return [str(n) for n in names]


def letterbox_params(image_hw: tuple[int, int], size: tuple[int, int]
                     ) -> tuple[tuple[int, int], tuple[float, float], tuple[int, int, int, int]]:
    """ultralytics' ``LetterBox`` (auto off, scale-up on, centred): the resized (h, w), the
    per-axis gains (y, x) as ``scale_boxes`` uses them, and the padding (top, bottom, left,
    right)."""
    h0, w0 = image_hw
    r = min(size[0] / h0, size[1] / w0)
    nh, nw = max(round(h0 * r), 1), max(round(w0 * r), 1)
    dh, dw = (size[0] - nh) / 2, (size[1] - nw) / 2
    pads = (round(dh - 0.1), round(dh + 0.1), round(dw - 0.1), round(dw + 0.1))
    return (nh, nw), (nh / h0, nw / w0), pads


def letterbox(rgb: np.ndarray, size: tuple[int, int], pad_value: int = 114) -> np.ndarray:
    """The image in a ``size`` canvas as ultralytics letterboxes it (bilinear resize)."""
    (nh, nw), _, (top, bottom, left, right) = letterbox_params(rgb.shape[:2], size)
    x = rgb if rgb.shape[:2] == (nh, nw) else cv2.resize(rgb, (nw, nh),
                                                         interpolation=cv2.INTER_LINEAR)
    return cv2.copyMakeBorder(x, top, bottom, left, right, cv2.BORDER_CONSTANT,
                              value=(pad_value,) * 3)


def prepare(rgb: np.ndarray, spec: DetectorSpec) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> the detector's (1, 3, h, w) float32 input."""
    if spec.resize != "letterbox":
        return spec.input.prepare(rgb)
    return spec.input.prepare(letterbox(rgb, spec.input.size, spec.pad_value))


def to_image(xyxy: np.ndarray, spec: DetectorSpec, image_hw: tuple[int, int]) -> np.ndarray:
    """Boxes in the model's input pixels -> the image's (through the letterbox or the
    stretch), clipped to the image."""
    h, w = spec.input.size
    xyxy = np.asarray(xyxy, np.float32).reshape(-1, 4).copy()
    if spec.resize == "letterbox":
        _, (gy, gx), (top, _, left, _) = letterbox_params(image_hw, (h, w))
        xyxy -= np.array([left, top, left, top], np.float32)
        xyxy /= np.array([gx, gy, gx, gy], np.float32)
    else:
        xyxy *= np.array([image_hw[1] / w, image_hw[0] / h] * 2, np.float32)
    return np.clip(xyxy, 0, [image_hw[1], image_hw[0], image_hw[1], image_hw[0]])


def decode(raw: np.ndarray, spec: DetectorSpec, image_hw: tuple[int, int]) -> Detections:
    """The model's output for one image -> mapped, thresholded, suppressed detections."""
    a = np.asarray(raw, np.float32)[0]
    c = len(spec.classes)
    ours = np.array([CLASS_ID.get(spec.class_map.get(n, ""), -1) for n in spec.classes])
    if spec.layout == "nms":                         # (N, 6): x0, y0, x1, y1, score, class
        cid = a[:, 5].astype(np.int64) if len(a) else np.zeros(0, np.int64)
        inside = (cid >= 0) & (cid < c)
        mapped = np.where(inside, ours[np.clip(cid, 0, max(c - 1, 0))], -1) if c else \
            np.full(len(a), -1)
        ok = (a[:, 4] >= spec.score_threshold) & (mapped >= 0) if len(a) else \
            np.zeros(0, bool)
        xyxy = to_image(a[ok, :4], spec, image_hw)
        score, mapped = a[ok, 4], mapped[ok]
        keep = np.argsort(-score, kind="stable")[:spec.max_detections]
        return Detections(xyxy[keep].astype(np.float32), score[keep].astype(np.float32),
                          mapped[keep].astype(np.uint8))
    if spec.layout == "yolov8":
        pred = a.T                                   # (N, 4 + C)
        box, cls_scores = pred[:, :4], pred[:, 4:4 + c]
    else:
        box, cls_scores = a[:, :4], a[:, 5:5 + c] * a[:, 4:5]   # objectness x class score
    best = cls_scores.argmax(1) if len(cls_scores) else np.zeros(0, np.int64)
    score = cls_scores[np.arange(len(best)), best] if len(best) else np.zeros(0, np.float32)
    mapped = ours[best] if len(best) else np.zeros(0, np.int64)
    ok = (score >= spec.score_threshold) & (mapped >= 0)
    box, score, mapped, best = box[ok], score[ok], mapped[ok], best[ok]
    # suppression as ultralytics does it: per detector class, on the boxes in the model's
    # input pixels (before they are mapped back and clipped)
    xyxy_in = np.stack([box[:, 0] - box[:, 2] / 2, box[:, 1] - box[:, 3] / 2,
                        box[:, 0] + box[:, 2] / 2, box[:, 1] + box[:, 3] / 2], 1)
    keep: list[int] = []
    for k in np.unique(best):
        idx = np.nonzero(best == k)[0]
        keep += idx[nms(xyxy_in[idx], score[idx], spec.iou_threshold)].tolist()
    keep = sorted(keep, key=lambda i: -score[i])[:spec.max_detections]
    xyxy = to_image(xyxy_in[keep], spec, image_hw)
    return Detections(xyxy.astype(np.float32), score[keep].astype(np.float32),
                      mapped[keep].astype(np.uint8))


class OnnxDetector:
    """``detect(rgb) -> Detections`` through ONNX Runtime, configured by a detector YAML
    (see the module docstring). The output's shape is checked against the layout and the
    class list when the model loads."""

    name = "onnx-detector"

    def __init__(self, path: str | Path, providers: list[str] | None = None,
                 threads: int | None = None):
        self.spec = read_detector_spec(path)
        self.session = ort_session(self.spec.model, providers, threads)
        self.input_name = self.session.get_inputs()[0].name
        out = self.session.get_outputs()[0]
        self.output_name = out.name
        shape = list(out.shape)
        c = len(self.spec.classes)
        want, axis, layout = {"yolov8": (4 + c, 1, "(1, 4 + C, N)"),
                              "yolov5": (5 + c, 2, "(1, N, 5 + C)"),
                              "nms": (6, 2, "(1, N, 6)")}[self.spec.layout]
        if len(shape) != 3 or (isinstance(shape[axis], int) and shape[axis] != want):
            raise InputError(f"{self.spec.source}: output {out.name!r} has shape {shape}; "
                             f"layout {self.spec.layout} with {c} classes expects {layout} "
                             f"with {want} on axis {axis}")

    def detect(self, rgb: np.ndarray) -> Detections:
        t0 = time.perf_counter()
        (raw,) = self.session.run([self.output_name],
                                  {self.input_name: prepare(rgb, self.spec)})
        dets = decode(raw, self.spec, rgb.shape[:2])
        dets.seconds = time.perf_counter() - t0
        return dets


def boxes_to_labels(dets: Detections, shape_hw: tuple[int, int],
                    image_hw: tuple[int, int] | None = None,
                    masks: list[np.ndarray] | None = None) -> np.ndarray:
    """A (H, W) uint8 label grid (255: no detection) of ``shape_hw`` (the depth grid) from
    boxes in ``image_hw`` pixels (default: the same grid). Overlaps go to the class that
    matters most (:data:`PRIORITY`); ``masks`` (one boolean image-sized mask per box, from a
    segmenter) restrict each box to its mask."""
    h, w = shape_hw
    ih, iw = image_hw or shape_hw
    labels = np.full((h, w), IGNORE_INDEX, np.uint8)
    rank = {CLASS_ID[n]: i for i, n in enumerate(PRIORITY)}
    order = sorted(range(len(dets)), key=lambda i: rank.get(int(dets.classes[i]), -1))
    sx, sy = w / iw, h / ih
    for i in order:
        x0, y0, x1, y1 = dets.boxes[i]
        c0, r0 = int(np.floor(x0 * sx)), int(np.floor(y0 * sy))
        c1, r1 = int(np.ceil(x1 * sx)), int(np.ceil(y1 * sy))
        if c1 <= c0 or r1 <= r0:
            continue
        if masks is None:
            labels[r0:r1, c0:c1] = dets.classes[i]
        else:
            m = masks[i] if masks[i].shape == (h, w) else cv2.resize(
                masks[i].astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
            box = np.zeros((h, w), bool)
            box[r0:r1, c0:c1] = True
            labels[box & m] = dets.classes[i]
    return labels
