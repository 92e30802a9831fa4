"""The top view of a closed-loop step: costmap, true geometry, footprint, MPPI rollouts.

North up, the costmap window filling the picture: free cells dark, inflation in grey,
inscribed cells orange, lethal cells white; the true obstacles outlined in red; sampled
rollouts in blue, the chosen plan in yellow, the path it follows (the global plan) in cyan;
the footprint in green; the goal in magenta.
:meth:`TopView.caption` adds the title (source, seed, outcome, time), the step's time, a
1 m bar and the legend once the episode's outcome is known.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from distill.core.classes import FLOOR
from distill.runtime.costmap import INSCRIBED, LETHAL

LEGEND = [("lethal", (255, 255, 255), "box"), ("inscribed", (230, 140, 40), "box"),
          ("inflation", (110, 110, 110), "box"), ("true obstacle", (220, 50, 50), "edge"),
          ("rollouts", (70, 110, 220), "line"), ("plan", (250, 220, 40), "line"),
          ("path", (60, 210, 230), "line"),
          ("robot", (60, 220, 90), "ring"), ("goal", (230, 60, 230), "dot")]


def _put(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.42) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), 1,
                cv2.LINE_AA)


class TopView:
    """Callable ``(state, step result, controller, world, goal) -> (H, W, 3) uint8 RGB``."""

    def __init__(self, robot_radius: float, resolution: float, scale: int = 4,
                 rollouts: int = 40, robot_height: float = 0.5):
        self.radius, self.res, self.scale = robot_radius, resolution, int(scale)
        self.rollouts, self.height = int(rollouts), robot_height

    def __call__(self, state: np.ndarray, res: Any, ctrl: Any, world: Any,
                 goal: np.ndarray) -> np.ndarray:
        costs = res.costmap
        h, w = costs.shape
        s = self.scale
        img = np.full((h, w, 3), 25, np.uint8)
        infl = (costs > 0) & (costs < INSCRIBED)
        g = (40 + costs.astype(np.float32) * 0.6).astype(np.uint8)
        img[infl] = np.stack([g[infl]] * 3, -1)
        img[costs == INSCRIBED] = (230, 140, 40)
        img[costs == LETHAL] = (255, 255, 255)
        img = cv2.resize(img, (w * s, h * s), interpolation=cv2.INTER_NEAREST)
        ox, oy = res.costmap_origin

        def px(xy: np.ndarray) -> np.ndarray:   # world -> pixel (row flip done at the end)
            q = (np.asarray(xy, np.float64).reshape(-1, 2) - (ox, oy)) / self.res * s
            return np.round(q * 16).astype(np.int32)   # 4 fractional bits for cv2

        kw = {"lineType": cv2.LINE_AA, "shift": 4}
        prims = world.scene.primitives(float(res.stamp_s), (float(state[0]), float(state[1])),
                                       world.cfg.person_clearance)
        tall = (prims.box_min[:, 2] < self.height) & (prims.box_max[:, 2] > 0) & \
            (prims.box_class != FLOOR)   # a polished floor stretch is no obstacle
        for lo, hi in zip(prims.box_min[tall], prims.box_max[tall], strict=True):
            a, b = px(lo[:2])[0], px(hi[:2])[0]
            cv2.rectangle(img, tuple(int(v) for v in a), tuple(int(v) for v in b),
                          (220, 50, 50), 1, **kw)
        for c in prims.cyl:
            if c[3] < self.height and c[4] > 0:
                cv2.circle(img, tuple(int(v) for v in px(c[:2])[0]), int(c[2] / self.res * s * 16),
                           (220, 50, 50), 1, **kw)
        cv2.polylines(img, [px(ctrl.path)], False, (60, 210, 230), 1, **kw)
        if ctrl.rollouts is not None:
            step = max(1, len(ctrl.rollouts) // self.rollouts)
            for r in ctrl.rollouts[::step]:
                cv2.polylines(img, [px(r)], False, (70, 110, 220), 1, **kw)
        cv2.polylines(img, [px(np.vstack([state[:2], ctrl.plan(state)]))], False,
                      (250, 220, 40), 2, **kw)
        c = px(state[:2])[0]
        cv2.circle(img, tuple(int(v) for v in c), int(self.radius / self.res * s * 16),
                   (60, 220, 90), 2, **kw)
        tip = px(state[:2] + self.radius * np.array([np.cos(state[2]), np.sin(state[2])]))[0]
        cv2.line(img, tuple(int(v) for v in c), tuple(int(v) for v in tip), (60, 220, 90), 2,
                 **kw)
        cv2.circle(img, tuple(int(v) for v in px(goal)[0]), 6 * 16, (230, 60, 230), -1, **kw)
        img = np.ascontiguousarray(img[::-1])
        bar = int(round(1.0 / self.res * s))   # 1 m
        y0 = img.shape[0] - 12
        cv2.line(img, (10, y0), (10 + bar, y0), (235, 235, 235), 2)
        _put(img, "1 m", (10 + bar // 2 - 10, y0 - 6))
        return img

    @staticmethod
    def caption(frames: list[np.ndarray], title: str, seconds_per_frame: float
                ) -> list[np.ndarray]:
        """``frames`` with a header (``title``, the frame's time) and the legend below."""
        if not frames:
            return frames
        w = frames[0].shape[1]
        foot = np.full((42, w, 3), 25, np.uint8)
        x, y = 6, 14
        for name, colour, kind in LEGEND:
            width = 14 + 8 * len(name) + 10
            if x + width > w:
                x, y = 6, y + 18
            if kind == "box":
                cv2.rectangle(foot, (x, y - 9), (x + 9, y), colour, -1)
            elif kind == "edge":
                cv2.rectangle(foot, (x, y - 9), (x + 9, y), colour, 1)
            elif kind == "line":
                cv2.line(foot, (x, y - 4), (x + 10, y - 4), colour, 2)
            else:
                cv2.circle(foot, (x + 5, y - 4), 4, colour, -1 if kind == "dot" else 1,
                           cv2.LINE_AA)
            _put(foot, name, (x + 14, y))
            x += width
        out = []
        for i, f in enumerate(frames):
            head = np.full((22, w, 3), 25, np.uint8)
            _put(head, f"{title}   t = {i * seconds_per_frame:.1f} s", (6, 15), 0.45)
            out.append(np.concatenate([head, f, foot], 0))
        return out
