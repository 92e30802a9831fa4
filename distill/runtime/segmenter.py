"""A promptable ONNX segmenter (SAM-style) that refines detector boxes into masks, run only
when an event asks for it (the paper's stack P3, "semantics triggered, not always on").

Two ONNX models, as segment-anything's exporter writes them (SAM) or as SAM 2's exporters
share them (sam2 ships none of its own):

- an image encoder: ``image`` (1, 3, S, S) -> ``image_embeddings`` (SAM), or ->
  ``high_res_feats_0``, ``high_res_feats_1``, ``image_embed`` (SAM 2);
- a prompt decoder taking the encoder's outputs by name, ``point_coords`` (1, K, 2),
  ``point_labels`` (1, K), ``mask_input`` (1, 1, 4e, 4e), ``has_mask_input`` (1,) and, where
  it has one, ``orig_im_size`` (2,); returning ``masks`` (1, M, h, w) logits (> 0: inside)
  and ``iou_predictions`` (1, M). Of M masks the one with the best predicted IoU is kept, as
  the predictors' users keep it; masks not at the frame's size come back by bilinear
  resampling of the logits, through the padded square where the input was padded.

A box is the prompt pair (x0, y0) label 2 and (x1, y1) label 3. A YAML says where they are::

    encoder: sam_vit_b_encoder.onnx
    decoder: sam_vit_b_decoder.onnx
    input: {size: [1024, 1024]}     # ImageNet mean/std unless given
    resize: longest_side            # SAM; sam2 for SAM 2; stretch (the default): both
                                    # sides to the input size

``resize: longest_side`` follows segment-anything's ``ResizeLongestSide`` and its
``SamOnnxModel``: the long side scaled to the input size (each side ``int(side * s +
0.5)``), normalised, zero-padded at the bottom and right to the square; the box corners
scaled by the same factors (``apply_coords``); ``orig_im_size`` the frame's (h, w), from
which the decoder itself crops the padding and resizes the masks back.

``resize: sam2`` follows sam2's ``SAM2Transforms``: the image as floats in [0, 1] resized
bilinearly to the square on both sides (no padding), normalised; the box corners divided by
the frame's width and height and times the input size (``transform_boxes``); the masks'
logits resized bilinearly to the frame (``postprocess_masks``). A frame larger than the
input is reduced by area averaging, where torchvision's ``Resize`` antialiases.

``stretch`` resizes both sides of the uint8 image to the input size by area averaging and
scales the boxes the same way.

:class:`~distill.runtime.trigger.EventTrigger` decides when to run it, and
:class:`MaskCache` carries the masks of the last refinement forward by the detector's boxes
between events.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from distill.core.errors import InputError
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.runtime.backend import InputSpec, ort_session, read_yaml
from distill.runtime.detector import Detections, box_iou

# what a prompt decoder takes besides the encoder's outputs (and, optionally, orig_im_size)
PROMPT_INPUTS = ("point_coords", "point_labels", "mask_input", "has_mask_input")

RESIZES = ("stretch", "longest_side", "sam2")


@dataclass
class SegmenterSpec:
    encoder: Path
    decoder: Path
    input: InputSpec
    source: str = ""
    resize: str = "stretch"


def longest_side_shape(h: int, w: int, side: int) -> tuple[int, int]:
    """segment-anything's ``get_preprocess_shape``: the long side to ``side``."""
    s = side / max(h, w)
    return int(h * s + 0.5), int(w * s + 0.5)


def prepare(rgb: np.ndarray, spec: SegmenterSpec) -> tuple[np.ndarray, np.ndarray]:
    """The encoder's (1, 3, S, S) input and the (x, y) factors that take image pixels to
    its pixels (for the prompts)."""
    h, w = rgb.shape[:2]
    sh, sw = spec.input.size
    mean, std = np.asarray(spec.input.mean, np.float32), np.asarray(spec.input.std, np.float32)
    if spec.resize == "stretch":
        return spec.input.prepare(rgb), np.array([sw / w, sh / h], np.float32)
    if spec.resize == "sam2":   # ToTensor, then Resize on the floats, then Normalize
        x = rgb.astype(np.float32) / 255.0
        if (h, w) != (sh, sw):
            x = cv2.resize(x, (sw, sh), interpolation=cv2.INTER_LINEAR
                           if sh >= h and sw >= w else cv2.INTER_AREA)
        x = (x - mean) / std
        return np.ascontiguousarray(x.transpose(2, 0, 1)[None]), \
            np.array([sw / w, sh / h], np.float32)
    nh, nw = longest_side_shape(h, w, max(sh, sw))
    x = rgb if (nh, nw) == (h, w) else cv2.resize(
        rgb, (nw, nh), interpolation=cv2.INTER_AREA if nh < h else cv2.INTER_LINEAR)
    x = (x.astype(np.float32) / 255.0 - mean) / std
    out = np.zeros((1, 3, sh, sw), np.float32)     # padded after normalising, as SAM does
    out[0, :, :nh, :nw] = x.transpose(2, 0, 1)
    return out, np.array([nw / w, nh / h], np.float32)


def mask_to_frame(logits: np.ndarray, h: int, w: int, spec: SegmenterSpec) -> np.ndarray:
    """An (h', w') mask's logits -> the (h, w) frame's bool mask: resized bilinearly (SAM 2's
    ``postprocess_masks``); where the input was padded (``longest_side``), first to the
    padded square and cropped to the image in it, as SAM's ``postprocess_masks`` does."""
    logits = np.asarray(logits, np.float32)
    if logits.shape == (h, w):
        return logits > 0
    if spec.resize == "longest_side":
        sh, sw = spec.input.size
        nh, nw = longest_side_shape(h, w, max(sh, sw))
        logits = cv2.resize(logits, (sw, sh), interpolation=cv2.INTER_LINEAR)[:nh, :nw]
    return cv2.resize(logits, (w, h), interpolation=cv2.INTER_LINEAR) > 0


def read_segmenter_spec(path: str | Path) -> SegmenterSpec:
    p = Path(path)
    y = read_yaml(p, "segmenter YAML")
    unknown = sorted(set(y) - {"encoder", "decoder", "input", "resize"})
    if unknown:
        raise InputError(f"{p}: unknown keys {unknown}; known keys are "
                         f"['decoder', 'encoder', 'input', 'resize']")
    resize = str(y.get("resize", "stretch"))
    if resize not in RESIZES:
        raise InputError(f"{p}: resize {resize!r}: one of {list(RESIZES)}")
    for key in ("encoder", "decoder"):
        if key not in y:
            raise InputError(f"{p}: '{key}' (an ONNX file) is required")
    inp = y.get("input") or {}
    size = tuple(int(v) for v in inp.get("size", (1024, 1024)))
    spec = InputSpec(size, tuple(inp.get("mean", IMAGENET_MEAN)),
                     tuple(inp.get("std", IMAGENET_STD)))

    def rel(f: str) -> Path:
        return Path(f) if Path(f).is_absolute() else p.parent / f

    return SegmenterSpec(rel(y["encoder"]), rel(y["decoder"]), spec, str(p), resize)


class OnnxSegmenter:
    """``masks(rgb, boxes) -> list of (H, W) bool``: one image encoding, one prompt decoding
    per box. ``calls`` counts the refinements (for the trigger's cost); ``last_scores`` holds
    the kept masks' predicted IoUs of the last call."""

    name = "onnx-segmenter"

    def __init__(self, path: str | Path, providers: list[str] | None = None,
                 threads: int | None = None):
        self.spec = read_segmenter_spec(path)
        self.encoder = ort_session(self.spec.encoder, providers, threads)
        self.decoder = ort_session(self.spec.decoder, providers, threads)
        names = [i.name for i in self.decoder.get_inputs()]
        features = [o.name for o in self.encoder.get_outputs()]
        # SAM's encoder output may carry another name; its decoder takes image_embeddings
        self.feature_names = (["image_embeddings"] if len(features) == 1
                              and "image_embeddings" in names else features)
        known = set(PROMPT_INPUTS) | {"orig_im_size"} | set(self.feature_names)
        missing = [n for n in PROMPT_INPUTS if n not in names]
        if missing or not set(self.feature_names) & set(names) or set(names) - known:
            raise InputError(
                f"{self.spec.source}: decoder {self.spec.decoder.name} takes {names}; "
                f"it lacks the inputs {missing or sorted(set(names) - known)} (a prompt "
                f"decoder takes the encoder's outputs {features} by name, "
                f"{list(PROMPT_INPUTS)}, and optionally orig_im_size)")
        self.orig_im_size = "orig_im_size" in names
        self.fed = [n for n in self.feature_names if n in names]   # what the decoder takes
        shape = self.decoder.get_inputs()[names.index("mask_input")].shape
        self.mask_side = int(shape[-1]) if isinstance(shape[-1], int) else None
        self.calls = 0
        self.seconds = 0.0
        self.last_scores: list[float] = []

    def masks(self, rgb: np.ndarray, boxes: np.ndarray) -> list[np.ndarray]:
        t0 = time.perf_counter()
        h, w = rgb.shape[:2]
        image, scale = prepare(rgb, self.spec)
        feats = dict(zip(self.feature_names,
                         self.encoder.run(None, {self.encoder.get_inputs()[0].name: image}),
                         strict=True))
        # a mask prompt is 4x the image embedding, the coarsest of the encoder's maps
        side = self.mask_side or 4 * min(f.shape[-1] for f in feats.values())
        out, scores = [], []
        for box in np.asarray(boxes, np.float32).reshape(-1, 4):
            feed = {**{n: feats[n] for n in self.fed},
                    "point_coords": (box.reshape(2, 2) * scale)[None],
                    "point_labels": np.array([[2, 3]], np.float32),
                    "mask_input": np.zeros((1, 1, side, side), np.float32),
                    "has_mask_input": np.zeros(1, np.float32)}
            if self.orig_im_size:
                feed["orig_im_size"] = np.array([h, w], np.float32)
            masks, iou = self.decoder.run(["masks", "iou_predictions"], feed)
            iou = np.asarray(iou, np.float32).reshape(-1)
            best = int(np.argmax(iou)) if masks.shape[1] > 1 else 0
            out.append(mask_to_frame(masks[0, best], h, w, self.spec))
            scores.append(float(iou[best]))
        self.last_scores = scores
        self.calls += 1
        self.seconds += time.perf_counter() - t0
        return out


def _warp(m: np.ndarray, old: np.ndarray, new: np.ndarray, hw: tuple[int, int]
          ) -> np.ndarray:
    """``m`` (a mask relative to box ``old``) mapped onto box ``new`` on an (h, w) image:
    moved with the box's corner and scaled with its size, so a person's mask grows as the
    person comes closer; what leaves the image is gone."""
    sx = (new[2] - new[0]) / max(float(old[2] - old[0]), 1e-6)
    sy = (new[3] - new[1]) / max(float(old[3] - old[1]), 1e-6)
    # box edges map onto box edges; pixel (column) i covers [i, i + 1), so its centre is
    # i + 0.5 on both sides of the map
    a = np.array([[sx, 0.0, new[0] - sx * old[0] + 0.5 * (sx - 1)],
                  [0.0, sy, new[1] - sy * old[1] + 0.5 * (sy - 1)]], np.float64)
    h, w = hw
    return cv2.warpAffine(m.astype(np.uint8), a, (w, h), flags=cv2.INTER_NEAREST) > 0


@dataclass
class MaskCache:
    """The masks of the last refinement, carried forward by the detector's boxes: a box
    that continues a refined one (same class, IoU >= ``iou`` with its box of the last
    frame) takes its mask, mapped from the box it was refined in onto the new box (moved
    and scaled; always from that box, so resampling does not accumulate); a box without
    one keeps the whole box."""

    iou: float = 0.3
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))
    masks: list[np.ndarray] = field(default_factory=list)
    anchors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    missed: list[int] = field(default_factory=list)   # the last carry's boxes without one

    def store(self, dets: Detections, masks: list[np.ndarray]) -> None:
        """The masks of ``dets``' boxes (refined or carried this frame), each relative to
        its box."""
        self.boxes, self.classes, self.masks = dets.boxes.copy(), dets.classes.copy(), masks
        self.anchors = dets.boxes.copy()

    def carry(self, dets: Detections, image_hw: tuple[int, int]) -> list[np.ndarray]:
        """One mask per box of ``dets``. A carried box replaces the cached one it continues,
        so a walking person's mask follows it frame by frame; ``missed`` lists the boxes
        that had none to carry (they keep the whole box)."""
        h, w = image_hw
        out = []
        self.missed = []
        for i in range(len(dets)):
            same = np.nonzero(self.classes == dets.classes[i])[0]
            ious = box_iou(dets.boxes[i], self.boxes[same])[0] if len(same) else np.zeros(0)
            if len(ious) and ious.max() >= self.iou:
                j = same[int(ious.argmax())]
                m = self.masks[j]
                if m.shape != (h, w):
                    m = cv2.resize(m.astype(np.uint8), (w, h),
                                   interpolation=cv2.INTER_NEAREST) > 0
                    self.masks[j] = m
                self.boxes[j] = dets.boxes[i]
                out.append(_warp(m, self.anchors[j], dets.boxes[i], (h, w)))
            else:
                self.missed.append(i)
                out.append(np.ones((h, w), bool))   # boxes_to_labels keeps it to the box
        return out
