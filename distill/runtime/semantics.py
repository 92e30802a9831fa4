"""Labels for the class-aware costmap from a detector, refined on demand by a segmenter.

The paper's stacks: P2 is the depth model plus a detector (its boxes are the labels), P3
adds a promptable segmenter that runs only when an event rule fires
(:mod:`~distill.runtime.trigger`) and whose masks are carried forward by the boxes between
events (:class:`~distill.runtime.segmenter.MaskCache`). :meth:`Semantics.labels` gives the
label grid for ``RuntimeFrame.labels`` and what it cost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distill.core.errors import InputError
from distill.core.validity import ValidityConfig, valid_mask
from distill.runtime.detector import boxes_to_labels
from distill.runtime.segmenter import MaskCache
from distill.runtime.trigger import EventTrigger


@dataclass
class SemanticsStep:
    """One frame's labels and their cost."""

    labels: np.ndarray                       # (H, W) uint8 on the depth grid, 255: none
    detections: int = 0
    fired: list[str] = field(default_factory=list)   # the rules that ran the segmenter
    ms: dict[str, float] = field(default_factory=dict)   # detector, segmenter (this frame)
    refined: int = 0                         # boxes the segmenter refined this frame


REFINE = ("event", "all")


class Semantics:
    """``detector.detect(rgb)`` every frame; with ``segmenter`` and ``trigger`` (P3) the
    boxes are refined into masks when the trigger fires and carried forward otherwise.

    ``refine``: which boxes an event refines. ``event`` (the default): the boxes the event
    is about, that is the new tracks and the boxes without a carried mask, while the others
    keep their carried masks; every box when a rule about the whole frame fired (coverage,
    entropy, refresh). ``all``: every box at every event. The image is encoded once per
    event either way; each box costs one prompt decoding."""

    def __init__(self, detector: Any, segmenter: Any = None,
                 trigger: EventTrigger | None = None, refine: str = "event"):
        if refine not in REFINE:
            raise InputError(f"semantics.refine_boxes={refine}: one of {list(REFINE)}")
        self.detector, self.segmenter, self.refine = detector, segmenter, refine
        self.trigger = trigger if trigger is not None or segmenter is None else EventTrigger()
        self.cache = MaskCache()
        self.frame = 0
        self.boxes_refined = 0

    def frame_labels(self, rgb: np.ndarray, tof: np.ndarray | None, conf: np.ndarray | None,
                     validity: ValidityConfig) -> SemanticsStep:
        """One frame's labels on its depth grid (``tof``'s shape, else ``rgb``'s), the
        trigger told the ToF's valid fraction under ``validity`` where a confidence image
        says it: what ``distill run`` and the ROS node both call."""
        grid = np.asarray(tof).shape[:2] if tof is not None else rgb.shape[:2]
        coverage = None
        if tof is not None and conf is not None:
            coverage = float(valid_mask(tof, conf, validity)[0].mean())
        return self.labels(rgb, grid, coverage)

    def labels(self, rgb: np.ndarray, grid_hw: tuple[int, int], coverage: float | None = None,
               entropy: float | None = None) -> SemanticsStep:
        t0 = time.perf_counter()
        dets = self.detector.detect(rgb)
        ms = {"detector": 1e3 * (time.perf_counter() - t0), "segmenter": 0.0}
        image_hw = rgb.shape[:2]
        fired: list[str] = []
        masks = None
        todo: list[int] = []
        if self.segmenter is not None:
            fired = self.trigger.update(self.frame, dets, coverage, entropy)
            if fired:
                t1 = time.perf_counter()
                if self.refine == "all" or self.trigger.global_event:
                    todo = list(range(len(dets)))
                    masks = [None] * len(dets)
                else:   # the event's boxes; the others keep their carried masks
                    masks = self.cache.carry(dets, image_hw)
                    todo = sorted(set(self.trigger.new_tracks) | set(self.cache.missed))
                for i, m in zip(todo, self.segmenter.masks(rgb, dets.boxes[todo]),
                                strict=True):
                    masks[i] = m
                self.boxes_refined += len(todo)
                ms["segmenter"] = 1e3 * (time.perf_counter() - t1)
                self.cache.store(dets, masks)
            else:
                masks = self.cache.carry(dets, image_hw)
        self.frame += 1
        return SemanticsStep(boxes_to_labels(dets, grid_hw, image_hw, masks), len(dets),
                             fired, ms, len(todo))
