"""Safeguards on learned depth: where it fills the ToF's holes, its errors become obstacles.

Every safeguard is a switch of :class:`SafeguardConfig` (``safeguards`` in a runtime
configuration) and touches learned depth only; ToF and LiDAR observations pass unchanged.

- ``floor_margin`` (a floor-plane test): a floor pixel whose depth comes out a fraction ``r``
  short lands ``r * h`` above the floor, ``h`` being the camera's height above it (the
  point slides along its ray towards the camera). With learned depth about 10 % off, the
  floor of a 0.35 m camera rises above Nav2's 5 cm band whenever the error exceeds 14 %.
  Learned points lower than ``floor_margin * h`` are therefore dropped; the floor plane is
  the base frame's ``z = 0`` (``T_base_camera``). What is lost is the bottom slice of real
  obstacles (under 10.5 cm at ``r = 0.3``), whose upper part still marks the same cell.
- ``floor_labels``: learned pixels that the segmentation (the model's own head, else
  ``RuntimeFrame.labels``) calls floor are dropped.
- ``edge_ratio`` (flying pixels): a learned pixel whose 3x3 neighbourhood spans more than
  this depth ratio sits on a depth edge, where a student smears foreground into background;
  it is dropped.
- ``persistence`` ``[k, n]``: a cell that only learned depth marks becomes lethal once
  learned points have hit it (or a neighbour) in ``k`` of its last ``n`` updates
  (:class:`MarkPersistence`).
  An error redrawn every frame never gets there; a real obstacle first seen by learned
  depth alone marks ``k - 1`` updates late (at 10 Hz and k = 3: 0.2 s, 12 cm at 0.6 m/s).
  Pending points still clear along their rays.

The pipeline counts every dropped pixel and point (``StepResult.counts``: ``guard_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from distill.data.classes import FLOOR


@dataclass
class SafeguardConfig:
    # the defaults: every safeguard on (benchmarks/bench_truth.py, docs/runtime.md)
    floor_margin: float | None = 0.3     # relative depth error r: learned points lower than
                                         # r * camera height above the floor are dropped
    floor_labels: bool = True            # drop learned pixels labelled floor
    edge_ratio: float | None = 1.15      # drop learned pixels on depth edges (3x3 max / min)
    persistence: tuple[int, int] | None = (3, 5)   # [k, n]: learned-only marks need k of n

    def __post_init__(self) -> None:
        if self.floor_margin is not None and not 0.0 < self.floor_margin < 1.0:
            raise ValueError(f"safeguards.floor_margin must be in (0, 1) or null, got "
                             f"{self.floor_margin}")
        if self.edge_ratio is not None and not self.edge_ratio > 1.0:
            raise ValueError(f"safeguards.edge_ratio must be > 1 (a depth ratio) or null, got "
                             f"{self.edge_ratio}")
        if self.persistence is not None:
            p = tuple(int(v) for v in self.persistence)
            if len(p) != 2 or not 1 <= p[0] <= p[1] <= 8:
                raise ValueError(f"safeguards.persistence must be [k, n] with 1 <= k <= n <= 8 "
                                 f"or null, got {self.persistence}")
            self.persistence = p

    @classmethod
    def off(cls) -> SafeguardConfig:
        """Every safeguard off: learned depth enters the costmap as in the paper."""
        return cls(floor_margin=None, floor_labels=False, edge_ratio=None, persistence=None)

    @property
    def any_pixel(self) -> bool:
        return self.floor_labels or self.edge_ratio is not None


def edge_pixels(depth: np.ndarray, ratio: float) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood (pixels with depth > 0) spans more than ``ratio``."""
    d = np.asarray(depth, np.float32)
    big = np.float32(1e9)
    hi = cv2.dilate(d, np.ones((3, 3), np.uint8))
    lo = cv2.erode(np.where(d > 0, d, big), np.ones((3, 3), np.uint8))
    return (d > 0) & (hi > np.float32(ratio) * lo)


def pixel_drops(cfg: SafeguardConfig, learned: np.ndarray, depth: np.ndarray,
                labels: np.ndarray | None, counts: dict[str, int]) -> np.ndarray | None:
    """The learned pixels the pixel safeguards drop (None: none apply)."""
    if not cfg.any_pixel or not learned.any():
        return None
    drop = np.zeros(learned.shape, bool)
    if cfg.floor_labels:
        if labels is None:
            counts["guard_no_labels"] = counts.get("guard_no_labels", 0) + 1
        else:
            floor = learned & (labels == FLOOR)
            counts["guard_floor_labels"] = counts.get("guard_floor_labels", 0) + int(floor.sum())
            drop |= floor
    if cfg.edge_ratio is not None:
        edge = learned & edge_pixels(np.where(learned, depth, 0.0), cfg.edge_ratio) & ~drop
        counts["guard_edges"] = counts.get("guard_edges", 0) + int(edge.sum())
        drop |= edge
    return drop


class MarkPersistence:
    """A bit history per costmap cell of the updates in which learned points hit it or one
    of its 8 neighbours.

    The grid lives on the costmap's world lattice: :meth:`filter` takes the window's origin
    cell, shifts the history with it (cells entering the window start empty), records this
    update's hit cells and says which points' cells reach ``k`` of the last ``n`` updates.
    """

    def __init__(self, k: int, n: int, shape: tuple[int, int]):
        self.k, self.n = int(k), int(n)
        self.mask = np.uint8((1 << self.n) - 1)
        self.history = np.zeros(shape, np.uint8)
        self.origin: tuple[int, int] | None = None
        self._popcount = np.array([bin(i).count("1") for i in range(256)], np.uint8)

    def _shift(self, origin: tuple[int, int]) -> None:
        if self.origin is None:
            self.origin = origin
            return
        dx, dy = origin[0] - self.origin[0], origin[1] - self.origin[1]
        self.origin = origin
        if dx == 0 and dy == 0:
            return
        h, w = self.history.shape
        fresh = np.zeros_like(self.history)
        if abs(dx) < w and abs(dy) < h:
            dst = (slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx)))
            src = (slice(max(0, dy), h - max(0, -dy)), slice(max(0, dx), w - max(0, -dx)))
            fresh[dst] = self.history[src]
        self.history = fresh

    def filter(self, origin_cell: tuple[int, int], rows: np.ndarray, cols: np.ndarray,
               inside: np.ndarray) -> np.ndarray:
        """Record this update's hits (cells of the points ``inside`` the window) and return,
        per point, whether its cell has been hit in at least k of the last n updates."""
        self._shift(origin_cell)
        hit = np.zeros(self.history.shape, np.uint8)
        hit[rows[inside], cols[inside]] = 1
        # a hit supports its 8 neighbours too: a surface on a cell edge (a wall at y = 0.6 m
        # on a 5 cm lattice) lands in one cell or the next as the robot moves
        hit = cv2.dilate(hit, np.ones((3, 3), np.uint8))
        self.history = ((self.history << 1) | hit) & self.mask
        ok = np.zeros(len(rows), bool)
        ok[inside] = self._popcount[self.history[rows[inside], cols[inside]]] >= self.k
        return ok
