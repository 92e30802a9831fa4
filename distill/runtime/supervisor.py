"""A safety supervisor: slow down, then stop, when the runtime doubts its learned depth.

The paper says a fixed-route specialist needs a safety supervisor for general deployment: a
student that drives its route well can be wrong anywhere else, and wrong learned depth is
wrong obstacles. The supervisor reads, per frame, what the runtime itself can check against
the robot's own sensors (never the world's truth):

- ``disagreement``: of the pixels where the ToF has a valid return, the share where the
  calibrated learned depth differs from it by more than ``tolerance`` (relative). The
  learned depth that fills the ToF's holes is the same model's output; where it contradicts
  the ToF it sees, its fill is suspect too;
- ``uncertain``: the share of learned pixels the model's own uncertainty head flags
  (``safeguards.uncertainty_ratio``; a model without the head contributes nothing);
- ``scale``: the calibration's health: a frame whose scale is ``lost`` or ``cold`` has no
  usable learned depth at all.

The doubt of a frame is the largest of ``disagreement / disagreement_stop``,
``uncertain / uncertain_stop`` and 1 for a lost scale; it is smoothed over ``window``
frames (the mean), so one bad frame does not stop the robot. The speed limit falls
linearly from 1 (of the robot's top speed) at ``slow_at`` to 0 at 1: a stopped robot
makes no progress, which the closed loop counts as stuck, never as success. On a robot the
limit is what Nav2's controller server takes as a ``nav2_msgs/SpeedLimit`` (percentage).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from distill.core.errors import InputError


@dataclass
class SupervisorConfig:
    enabled: bool = False
    tolerance: float = 0.15          # relative learned-vs-ToF difference that disagrees
    disagreement_stop: float = 0.5   # share of disagreeing ToF pixels that means full doubt
    uncertain_stop: float = 0.5      # share of learned pixels the uncertainty head flags
    min_pixels: int = 50             # fewer valid ToF pixels: no disagreement measured
    slow_at: float = 0.5             # doubt from which the speed limit falls (to 0 at 1)
    window: int = 5                  # frames the doubt is averaged over

    def __post_init__(self) -> None:
        for k in ("tolerance", "disagreement_stop", "uncertain_stop"):
            if not getattr(self, k) > 0:
                raise InputError(f"supervisor.{k} must be > 0, got {getattr(self, k)}")
        if not 0.0 <= self.slow_at < 1.0:
            raise InputError(f"supervisor.slow_at must be in [0, 1), got {self.slow_at}")
        if int(self.window) < 1 or int(self.min_pixels) < 1:
            raise InputError(f"supervisor.window and min_pixels must be >= 1, got "
                             f"{self.window}, {self.min_pixels}")


def disagreement(learned: np.ndarray | None, tof: np.ndarray, valid: np.ndarray,
                 tolerance: float, min_pixels: int) -> float | None:
    """The share of valid ToF pixels where ``learned`` (metres, 0 = none) is off by more
    than ``tolerance`` of the ToF depth; None with fewer than ``min_pixels`` to compare."""
    if learned is None:
        return None
    both = valid & (learned > 0)
    n = int(np.count_nonzero(both))
    if n < min_pixels:
        return None
    t, d = tof[both], learned[both]
    return float(np.count_nonzero(np.abs(d - t) > tolerance * t)) / n


class Supervisor:
    """Turns the runtime's per-frame evidence into a speed limit (a fraction of top speed)."""

    def __init__(self, cfg: SupervisorConfig | None = None):
        self.cfg = cfg or SupervisorConfig()
        self._doubts: deque[float] = deque(maxlen=int(self.cfg.window))
        self.frames = 0
        self.slowed = 0
        self.stopped = 0

    def doubt(self, disagree: float | None, uncertain: float | None, health: str | None
              ) -> float:
        """This frame's doubt in [0, 1] (before smoothing)."""
        c = self.cfg
        terms = [0.0]
        if disagree is not None:
            terms.append(disagree / c.disagreement_stop)
        if uncertain is not None:
            terms.append(uncertain / c.uncertain_stop)
        if health in ("lost", "cold"):
            terms.append(1.0)
        return float(min(1.0, max(terms)))

    def update(self, disagree: float | None, uncertain: float | None,
               health: str | None) -> float:
        """Record one frame's evidence; returns the speed limit in [0, 1]."""
        self.frames += 1
        if not self.cfg.enabled:
            return 1.0
        self._doubts.append(self.doubt(disagree, uncertain, health))
        d = float(np.mean(self._doubts))
        limit = float(np.clip((1.0 - d) / (1.0 - self.cfg.slow_at), 0.0, 1.0))
        self.slowed += limit < 1.0
        self.stopped += limit == 0.0
        return limit

    def stats(self) -> dict[str, int]:
        return {"frames": self.frames, "slowed": int(self.slowed), "stopped": int(self.stopped)}
