"""When the on-demand segmenter runs: configurable event rules over the detector's boxes,
the ToF coverage and the student's uncertainty (the paper's "semantics triggered, not
always on"). Between events the masks are carried forward
(:class:`~distill.runtime.segmenter.MaskCache`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.core.classes import CLASS_ID, check_class_names
from distill.core.errors import InputError
from distill.runtime.detector import Detections, box_iou


@dataclass
class TriggerConfig:
    """When the segmenter runs (each rule can be switched off with null)."""

    new_track_classes: tuple[str, ...] = ("person", "glass")   # a detection of these that
                                                               # continues no recent box
                                                               # (IoU < track_iou)
    track_iou: float = 0.3
    track_memory: int = 5                   # a box continues any box of the last n frames
                                            # (a detection missed for a frame or two is
                                            # not a new track)
    confirm_frames: int = 2                 # a new track counts once seen in this many
                                            # frames in a row (a one-frame false positive
                                            # or class confusion does not fire)
    coverage_below: float | None = 0.3      # the valid ToF fraction falls below this
    entropy_above: float | None = None      # the student's mean segmentation entropy (nats)
                                            # where learned depth marks near the robot
    refresh_every: int | None = None        # at least every n frames
    min_gap: int = 1                        # never twice within this many frames

    def __post_init__(self) -> None:
        self.new_track_classes = check_class_names(self.new_track_classes,
                                                   "trigger.new_track_classes")
        if self.min_gap < 1 or self.track_memory < 1 or self.confirm_frames < 1 or (
                self.refresh_every is not None and self.refresh_every < 1):
            raise InputError(f"trigger: min_gap, track_memory and refresh_every (or null) "
                             f">= 1 expected, got {self.min_gap}, {self.track_memory} and "
                             f"{self.refresh_every}")


class EventTrigger:
    """``update(frame, dets, coverage, entropy) -> reasons``: the rules that fire this frame
    (empty: no refinement; a frame without boxes never fires, there is nothing to refine).
    It remembers the boxes of the last ``track_memory`` frames (for new tracks) and the
    last frame it fired (for ``min_gap`` and ``refresh_every``); ``fired`` / ``frames`` is
    the trigger rate."""

    def __init__(self, cfg: TriggerConfig | None = None):
        self.cfg = cfg or TriggerConfig()
        self.recent: list[Detections] = []   # the last track_memory frames' boxes
        self.last_fired: int | None = None
        self.fired = 0
        self.frames = 0
        self.new_tracks: list[int] = []   # this frame's boxes that start a track
        self.global_event = False         # a rule about the whole frame fired (coverage,
                                          # entropy, refresh): every box wants refining

    def update(self, frame: int, dets: Detections, coverage: float | None = None,
               entropy: float | None = None) -> list[str]:
        cfg, reasons = self.cfg, []
        watched = {CLASS_ID[c] for c in cfg.new_track_classes}
        self.new_tracks = [i for i in range(len(dets)) if int(dets.classes[i]) in watched
                           and self._new_track(dets.boxes[i], int(dets.classes[i]))]
        if self.new_tracks:
            k = int(dets.classes[self.new_tracks[0]])
            reasons.append(f"new {[n for n, v in CLASS_ID.items() if v == k][0]}")
        n_track = len(reasons)
        if cfg.coverage_below is not None and coverage is not None \
                and coverage < cfg.coverage_below:
            reasons.append(f"ToF coverage {coverage:.2f}")
        if cfg.entropy_above is not None and entropy is not None and entropy > cfg.entropy_above:
            reasons.append(f"entropy {entropy:.2f}")
        since = None if self.last_fired is None else frame - self.last_fired
        if cfg.refresh_every is not None and (since is None or since >= cfg.refresh_every):
            reasons.append("refresh")
        self.global_event = len(reasons) > n_track
        self.recent = (self.recent + [dets])[-(cfg.track_memory + cfg.confirm_frames):]
        self.frames += 1
        # nothing to refine without a box
        if reasons and len(dets) and (since is None or since >= cfg.min_gap):
            self.last_fired = frame
            self.fired += 1
            return reasons
        return []

    def _new_track(self, box: np.ndarray, k: int) -> bool:
        """``box`` (class ``k``) continues boxes of the last ``confirm_frames - 1`` frames,
        one after another, and the first of them continues nothing of the
        ``track_memory`` frames before it: a track that starts now."""
        cfg = self.cfg
        chain = cfg.confirm_frames - 1
        if len(self.recent) < chain:
            return False
        cur = np.asarray(box, np.float32)[None]
        for d in reversed(self.recent[len(self.recent) - chain:]):   # walk the track back
            cand = d.boxes[d.classes == k]
            if not len(cand):
                return False
            iou = box_iou(cur, cand)[0]
            if iou.max() < cfg.track_iou:
                return False
            cur = cand[int(iou.argmax())][None]
        older = [d.boxes[d.classes == k] for d in
                 self.recent[max(0, len(self.recent) - chain - cfg.track_memory):
                             len(self.recent) - chain]]
        older = np.concatenate(older) if older else np.zeros((0, 4), np.float32)
        return not len(older) or box_iou(cur, older).max() < cfg.track_iou
