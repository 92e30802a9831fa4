"""A simulated object detector and segmenter from the synthetic world's truth, with an error
model, so the class-aware configurations can be measured against true occupancy with
detector labels (the paper's P2/P3) beside the student's segmentation and the true labels.

Per frame, from the render's first-surface object ids, classes and depth:

- **misses** rise with distance and occlusion: an object of a detected class whose visible
  pixels have median depth d and count n is found with probability
  ``p_max * exp(-d / miss_scale_m) * min(1, n / min_pixels)`` (a far or mostly hidden
  object is found less often);
- **box jitter**: each side of the visible pixels' box moves by a normal draw of
  ``jitter`` x the box's size;
- **confusion**: with ``confusion`` probability a found object gets another detected class;
- **false positives**: a Poisson number (mean ``false_positives`` per frame) of boxes of
  random class, size and place;
- the simulated **segmenter** returns the true mask of the box's dominant object, with its
  boundary grown or shrunk by up to ``mask_error_px`` pixels (a box with no object: the
  box).

Draws are a function of (seed, frame index): a replay is reproducible. The defaults are
this project's assumptions, not measurements of a real detector; docs/runtime.md says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from distill.core.classes import CLASS_ID, check_class_names
from distill.core.errors import InputError
from distill.runtime.detector import Detections


@dataclass
class SimDetectorConfig:
    classes: tuple[str, ...] = ("person", "furniture", "glass")   # what it detects
    p_max: float = 0.95          # detection probability of a near, fully visible object
    miss_scale_m: float = 12.0   # exp(-d / scale): 0.66 at 5 m
    min_pixels: int = 150        # fewer visible pixels than this: found less often
    jitter: float = 0.05         # box side noise, a fraction of the box size (1 sigma)
    confusion: float = 0.03      # a found object labelled as another detected class
    false_positives: float = 0.1   # Poisson mean of spurious boxes per frame
    mask_error_px: int = 2       # segmenter boundary error, pixels (grow or shrink)
    score: float = 0.8           # the score given to every box

    def __post_init__(self) -> None:
        self.classes = check_class_names(self.classes, "sim_detector.classes")
        if not 0 <= self.p_max <= 1 or not 0 <= self.confusion <= 1 \
                or self.false_positives < 0 or self.miss_scale_m <= 0:
            raise InputError("sim_detector: p_max and confusion in [0, 1], "
                             "false_positives >= 0 and miss_scale_m > 0 are expected")


class SimulatedDetector:
    """``feed(view, index)`` with the frame's render, then ``detect(rgb)``; ``masks(rgb,
    boxes)`` is the simulated segmenter (``calls`` counts its runs)."""

    name = "simulated-detector"

    def __init__(self, cfg: SimDetectorConfig | None = None, seed: int = 0):
        self.cfg = cfg or SimDetectorConfig()
        self.seed = int(seed)
        self.ids = np.array([CLASS_ID[c] for c in self.cfg.classes], np.uint8)
        self.view = None
        self.index = 0
        self.calls = 0

    def feed(self, view, index: int) -> None:
        self.view, self.index = view, int(index)

    def _rng(self, salt: int) -> np.random.Generator:
        return np.random.default_rng((self.seed, self.index, salt))

    def detect(self, rgb: np.ndarray) -> Detections:
        if self.view is None:
            raise InputError("SimulatedDetector: feed(view, index) before detect()")
        cfg, rng = self.cfg, self._rng(0)
        prim = self.view.primary
        obj, cls, depth = prim.obj, prim.cls, prim.depth
        h, w = obj.shape
        boxes, classes = [], []
        keep = np.isin(cls, self.ids) & (obj >= 0)
        for o in np.unique(obj[keep]):
            m = obj == o
            n = int(m.sum())
            d = float(np.median(depth[m]))
            p = cfg.p_max * np.exp(-d / cfg.miss_scale_m) * min(1.0, n / cfg.min_pixels)
            if rng.random() >= p:
                continue
            rows, cols = np.nonzero(m)
            box = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1],
                           np.float32)
            size = np.array([box[2] - box[0], box[3] - box[1]] * 2, np.float32)
            box = box + rng.normal(0.0, cfg.jitter, 4).astype(np.float32) * size
            k = int(np.bincount(cls[m]).argmax())
            if len(self.ids) > 1 and rng.random() < cfg.confusion:
                k = int(rng.choice(self.ids[self.ids != k]))
            boxes.append(box)
            classes.append(k)
        for _ in range(rng.poisson(cfg.false_positives)):
            bw, bh = rng.uniform(0.05, 0.3) * w, rng.uniform(0.1, 0.5) * h
            x0, y0 = rng.uniform(0, w - bw), rng.uniform(0, h - bh)
            boxes.append(np.array([x0, y0, x0 + bw, y0 + bh], np.float32))
            classes.append(int(rng.choice(self.ids)))
        if not boxes:
            return Detections()
        b = np.clip(np.stack(boxes), 0, [w, h, w, h]).astype(np.float32)
        sy, sx = rgb.shape[0] / h, rgb.shape[1] / w
        b *= np.array([sx, sy, sx, sy], np.float32)
        return Detections(b, np.full(len(b), cfg.score, np.float32),
                          np.array(classes, np.uint8))

    def masks(self, rgb: np.ndarray, boxes: np.ndarray) -> list[np.ndarray]:
        """The true mask of each box's dominant object, its boundary off by up to
        ``mask_error_px`` (at the render's size, resized to ``rgb``'s)."""
        if self.view is None:
            raise InputError("SimulatedDetector: feed(view, index) before masks()")
        rng = self._rng(1)
        obj = self.view.primary.obj
        h, w = obj.shape
        sy, sx = h / rgb.shape[0], w / rgb.shape[1]
        e = self.cfg.mask_error_px
        out = []
        for x0, y0, x1, y1 in np.asarray(boxes, np.float32).reshape(-1, 4):
            r0, r1 = int(max(0, y0 * sy)), int(min(h, np.ceil(y1 * sy)))
            c0, c1 = int(max(0, x0 * sx)), int(min(w, np.ceil(x1 * sx)))
            inside = obj[r0:r1, c0:c1]
            ids = inside[inside >= 0]
            if ids.size == 0:
                m = np.zeros((h, w), bool)
                m[r0:r1, c0:c1] = True
            else:
                m = obj == np.bincount(ids).argmax()
                k = int(rng.integers(-e, e + 1)) if e > 0 else 0
                if k:
                    kernel = np.ones((2 * abs(k) + 1, 2 * abs(k) + 1), np.uint8)
                    op = cv2.dilate if k > 0 else cv2.erode
                    m = op(m.astype(np.uint8), kernel) > 0
            if m.shape != rgb.shape[:2]:
                m = cv2.resize(m.astype(np.uint8), (rgb.shape[1], rgb.shape[0]),
                               interpolation=cv2.INTER_NEAREST) > 0
            out.append(m)
        self.calls += 1
        return out
