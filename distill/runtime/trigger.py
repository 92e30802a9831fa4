"""When the on-demand segmenter runs: configurable event rules over the detector's boxes,
the ToF coverage and the student's uncertainty (the paper's "semantics triggered, not
always on"). Between events the masks are carried forward
(:class:`~distill.runtime.segmenter.MaskCache`).
"""

from __future__ import annotations

from dataclasses import dataclass

from distill.core.classes import CLASS_ID
from distill.core.errors import InputError
from distill.runtime.detector import Detections, box_iou


@dataclass
class TriggerConfig:
    """When the segmenter runs (each rule can be switched off with null)."""

    new_track_classes: tuple[str, ...] = ("person", "glass")   # a detection of these that
                                                               # continues no box of the
                                                               # last frame (IoU < track_iou)
    track_iou: float = 0.3
    coverage_below: float | None = 0.3      # the valid ToF fraction falls below this
    entropy_above: float | None = None      # the student's mean segmentation entropy (nats)
                                            # where learned depth marks near the robot
    refresh_every: int | None = None        # at least every n frames
    min_gap: int = 1                        # never twice within this many frames

    def __post_init__(self) -> None:
        self.new_track_classes = tuple(self.new_track_classes)
        unknown = [c for c in self.new_track_classes if c not in CLASS_ID]
        if unknown:
            raise InputError(f"trigger.new_track_classes: unknown classes {unknown}; ours "
                             f"are {list(CLASS_ID)}")
        if self.min_gap < 1 or (self.refresh_every is not None and self.refresh_every < 1):
            raise InputError(f"trigger: min_gap >= 1 and refresh_every >= 1 (or null), got "
                             f"{self.min_gap} and {self.refresh_every}")


class EventTrigger:
    """``update(frame, dets, coverage, entropy) -> reasons``: the rules that fire this frame
    (empty: no refinement; a frame without boxes never fires, there is nothing to refine).
    It remembers the last frame's boxes (for new tracks) and the last frame it fired (for
    ``min_gap`` and ``refresh_every``); ``fired`` / ``frames`` is the trigger rate."""

    def __init__(self, cfg: TriggerConfig | None = None):
        self.cfg = cfg or TriggerConfig()
        self.prev: Detections | None = None
        self.last_fired: int | None = None
        self.fired = 0
        self.frames = 0

    def update(self, frame: int, dets: Detections, coverage: float | None = None,
               entropy: float | None = None) -> list[str]:
        cfg, reasons = self.cfg, []
        watched = {CLASS_ID[c] for c in cfg.new_track_classes}
        for i in range(len(dets)):
            k = int(dets.classes[i])
            if k not in watched:
                continue
            same = [] if self.prev is None else [
                j for j in range(len(self.prev)) if int(self.prev.classes[j]) == k]
            best = box_iou(dets.boxes[i], self.prev.boxes[same]).max() if same else 0.0
            if best < cfg.track_iou:
                reasons.append(f"new {[n for n, v in CLASS_ID.items() if v == k][0]}")
                break
        if cfg.coverage_below is not None and coverage is not None \
                and coverage < cfg.coverage_below:
            reasons.append(f"ToF coverage {coverage:.2f}")
        if cfg.entropy_above is not None and entropy is not None and entropy > cfg.entropy_above:
            reasons.append(f"entropy {entropy:.2f}")
        since = None if self.last_fired is None else frame - self.last_fired
        if cfg.refresh_every is not None and (since is None or since >= cfg.refresh_every):
            reasons.append("refresh")
        self.prev = dets
        self.frames += 1
        # nothing to refine without a box
        if reasons and len(dets) and (since is None or since >= cfg.min_gap):
            self.last_fired = frame
            self.fired += 1
            return reasons
        return []
