"""Safeguards on learned depth: where it fills the ToF's holes, its errors become obstacles.

Every safeguard is a switch of :class:`SafeguardConfig` (``safeguards`` in a runtime
configuration). All but one touch learned depth only (``glass_contact`` gives glass pixels
learned depth of its own); ``tof_edge_ratio`` filters the ToF's own flying pixels, and LiDAR
observations pass unchanged.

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
- ``tof_edge_ratio`` (the ToF's own flying pixels): a ToF pixel on a depth edge (its 3x3
  neighbourhood of valid ToF pixels spans more than this ratio) mixes foreground and
  background returns and lands in the free space between them; it leaves the obstacle
  cloud. The only safeguard on a sensor: it changes ``L+S`` too.
- ``glass_contact``: depth models see through glass and the ToF gets no return from it, but
  a pane stands on the floor and its floor line is in the image. Glass pixels (by the
  segmentation) without a valid ToF return take the depth at which their ray meets the
  pane: the vertical plane through the feet (where the floor line meets the ground plane)
  of the columns ``glass_span`` to either side (:func:`glass_contact_depth`); the glass
  becomes an obstacle where it is, not the room behind it.
- ``glass_keep``: closer than about 1.4 m a pane's floor line leaves the view, the rule can
  no longer place it, and learned depth looks through it; its rays would clear the marks
  the pane left from farther away. The costmap keeps the marks of glass pixels against
  every later ray (``CostmapConfig.keep_classes``); the window moving on, a mark of another
  class or a recovery's clear replace them.
- ``uncertainty_ratio`` (0.2): a student with an uncertainty head (``model.uncertainty``)
  predicts the log of its expected absolute error, ``log_b``; learned pixels whose expected
  error exceeds this fraction of their depth are dropped. A model without the head is
  counted (``guard_no_uncertainty``) and passes unchanged.

A contradiction test with the LiDAR (learned points on the scan plane nearer than its
return) was measured and dropped: 3 % of learned points lie within 5 cm of the plane and
the truth table did not move.

The pipeline counts every dropped pixel and point (``StepResult.counts``: ``guard_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from distill.core.classes import FLOOR
from distill.core.errors import InputError
from distill.core.glass import EDGE_ON_COS, GroundRays, glass_contact_depth  # noqa: F401
from distill.runtime.costmap import shift_window


@dataclass
class SafeguardConfig:
    # the defaults: every safeguard on (benchmarks/bench_truth.py, docs/runtime.md); the
    # uncertainty gate acts only on a model with the log_b head
    floor_margin: float | None = 0.3     # relative depth error r: learned points lower than
                                         # r * camera height above the floor are dropped
    floor_labels: bool = True            # drop learned pixels labelled floor
    edge_ratio: float | None = 1.15      # drop learned pixels on depth edges (max / min over
    edge_window: int = 5                 # an edge_window x edge_window neighbourhood)
    persistence: tuple[int, int] | None = (3, 5)   # [k, n]: learned-only marks need k of n
    tof_edge_ratio: float | None = 1.15  # drop ToF pixels on depth edges from the cloud
    glass_contact: bool = True           # glass pixels get the depth of their pane's floor line
    glass_span: int = 4                  # columns either side whose feet give the pane's
                                         # direction (0: the plane facing the camera)
    glass_keep: bool = True              # cells marked by glass pixels stay marked against
                                         # later rays (depth looking through the pane up close)
    uncertainty_ratio: float | None = 0.2    # drop learned pixels whose expected error
                                             # (the model's log_b head) exceeds this x depth
    floor_from_tof: bool = False         # the floor margin from the ToF's own floor: k x the
    floor_tof_k: float = 2.0             # 90th percentile of learned depth's error on the
    floor_margin_min: float = 0.05       # ToF's valid floor pixels, within [floor_margin_min,
    floor_tof_hold_s: float = 2.0        # floor_margin]; held this long where the ToF has no
                                         # floor (polished), then floor_margin again

    def __post_init__(self) -> None:
        if self.floor_margin is not None and not 0.0 < self.floor_margin < 1.0:
            raise InputError(f"safeguards.floor_margin must be in (0, 1) or null, got "
                             f"{self.floor_margin}")
        if self.edge_ratio is not None and not self.edge_ratio > 1.0:
            raise InputError(f"safeguards.edge_ratio must be > 1 (a depth ratio) or null, got "
                             f"{self.edge_ratio}")
        if self.persistence is not None:
            p = tuple(int(v) for v in self.persistence)
            if len(p) != 2 or not 1 <= p[0] <= p[1] <= 8:
                raise InputError(f"safeguards.persistence must be [k, n] with 1 <= k <= n <= 8 "
                                 f"or null, got {self.persistence}")
            self.persistence = p
        if self.uncertainty_ratio is not None and not self.uncertainty_ratio > 0.0:
            raise InputError(f"safeguards.uncertainty_ratio must be > 0 (a fraction of the "
                             f"depth) or null, got {self.uncertainty_ratio}")
        if self.edge_window not in (3, 5, 7):
            raise InputError(f"safeguards.edge_window must be 3, 5 or 7 (pixels of the "
                             f"working grid), got {self.edge_window}")
        if not isinstance(self.glass_span, int) or self.glass_span < 0:
            raise InputError(f"safeguards.glass_span must be an integer >= 0 (columns of the "
                             f"working grid), got {self.glass_span}")
        if not 0.0 < self.floor_margin_min < 1.0 or not self.floor_tof_k > 0 \
                or not self.floor_tof_hold_s >= 0:
            raise InputError(f"safeguards: floor_margin_min must be in (0, 1), floor_tof_k > 0 "
                             f"and floor_tof_hold_s >= 0, got {self.floor_margin_min}, "
                             f"{self.floor_tof_k}, {self.floor_tof_hold_s}")
        if self.tof_edge_ratio is not None and not self.tof_edge_ratio > 1.0:
            raise InputError(f"safeguards.tof_edge_ratio must be > 1 (a depth ratio) or null, "
                             f"got {self.tof_edge_ratio}")

    @classmethod
    def off(cls) -> SafeguardConfig:
        """Every safeguard off: learned depth enters the costmap as in the paper."""
        return cls(floor_margin=None, floor_labels=False, edge_ratio=None, persistence=None,
                   tof_edge_ratio=None, glass_contact=False, glass_keep=False,
                   uncertainty_ratio=None)


_3X3 = np.ones((3, 3), np.uint8)


def edge_pixels(depth: np.ndarray, ratio: float, among: np.ndarray | None = None,
                window: int = 3) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood (pixels with depth > 0, and of ``among`` when given)
    spans more than ``ratio``. Masking multiplies (a branch-free pass) rather than
    ``np.where``: this runs twice per frame inside the runtime's 3 ms."""
    d = np.asarray(depth, np.float32)
    if among is not None:
        d = d * among
    kernel = _3X3 if window == 3 else np.ones((window, window), np.uint8)
    hi = cv2.dilate(d, kernel)
    lo = cv2.erode(d + np.float32(1e9) * (d <= 0), kernel)
    return (d > 0) & (hi > np.float32(ratio) * lo)


def _bump(counts: dict[str, int], key: str, n: int) -> None:
    counts[key] = counts.get(key, 0) + int(n)


def uncertain_pixels(cfg: SafeguardConfig, log_b: np.ndarray | None, pred: np.ndarray,
                     counts: dict[str, int]) -> np.ndarray | None:
    """Pixels of ``pred``'s grid whose expected depth error (``exp(log_b)``, the model's
    uncertainty head, resized to that grid by nearest neighbour: a gate, not a depth)
    exceeds ``uncertainty_ratio`` times the predicted depth; the ratio does not depend on the
    calibrated scale. NaN in ``log_b`` drops nothing, +inf drops. A model without the head
    is counted (``guard_no_uncertainty``) and nothing is dropped."""
    if cfg.uncertainty_ratio is None:
        return None
    if log_b is None:
        _bump(counts, "guard_no_uncertainty", 1)
        return None
    lb = np.asarray(log_b, np.float32)
    if lb.shape != pred.shape:
        lb = cv2.resize(lb, (pred.shape[1], pred.shape[0]), interpolation=cv2.INTER_NEAREST)
    return cv2.exp(lb) > np.float32(cfg.uncertainty_ratio) * pred


def pixel_drops(cfg: SafeguardConfig, learned: np.ndarray, tof: np.ndarray, depth: np.ndarray,
                labels: np.ndarray | None, counts: dict[str, int],
                uncertain: np.ndarray | None = None) -> np.ndarray | None:
    """The pixels the pixel safeguards take out of the obstacle cloud (None: none): learned
    pixels on the floor, on depth edges or uncertain, ToF pixels on depth edges."""
    drop = np.zeros(learned.shape, bool)
    if learned.any():
        if uncertain is not None:
            unsure = learned & uncertain
            _bump(counts, "guard_uncertain", np.count_nonzero(unsure))
            drop |= unsure
        if cfg.floor_labels:
            if labels is None:
                _bump(counts, "guard_no_labels", 1)
            else:
                floor = learned & (labels == FLOOR)
                _bump(counts, "guard_floor_labels", np.count_nonzero(floor))
                drop |= floor
        if cfg.edge_ratio is not None:
            edge = edge_pixels(depth, cfg.edge_ratio, learned, cfg.edge_window) & ~drop
            _bump(counts, "guard_edges", np.count_nonzero(edge))
            drop |= edge
    if cfg.tof_edge_ratio is not None and tof.any():
        flying = edge_pixels(depth, cfg.tof_edge_ratio, tof)
        _bump(counts, "guard_tof_edges", np.count_nonzero(flying))
        drop |= flying
    return drop if drop.any() else None


class FloorMargin:
    """The floor-plane test's margin from the ToF's own floor (``floor_from_tof``).

    ``floor_margin`` is the relative depth error that a floor pixel may have: the fixed 0.3
    drops learned points under 10.5 cm at a 0.35 m camera, most of a box under the LiDAR's
    scan plane. Where the ToF sees the floor, the error learned depth makes there is
    measured, not assumed: on valid ToF pixels whose point lies on the floor (within
    ``FLOOR_BAND`` of z = 0), the 90th percentile of ``|learned / tof - 1|`` times
    ``floor_tof_k`` is the margin, within ``[floor_margin_min, floor_margin]``. Where the ToF
    has no floor (a polished stretch) the last measured margin holds for
    ``floor_tof_hold_s``, then the fixed margin returns.
    """

    FLOOR_BAND = 0.02   # m: a ToF point this close to z = 0 is the floor
    MIN_PIXELS = 50

    def __init__(self, cfg: SafeguardConfig):
        self.cfg = cfg
        self.margin: float | None = None
        self.stamp = -np.inf

    def update(self, learned: np.ndarray, tof: np.ndarray, tof_valid: np.ndarray,
               heights: np.ndarray, stamp: float) -> float:
        """The margin for this frame; ``heights``: each pixel's ToF point height (m)."""
        cfg = self.cfg
        floor = tof_valid & (np.abs(heights) < self.FLOOR_BAND) & (learned > 0)
        if np.count_nonzero(floor) >= self.MIN_PIXELS:
            err = np.abs(learned[floor] / tof[floor] - 1.0)
            self.margin = float(np.clip(cfg.floor_tof_k * np.quantile(err, 0.9),
                                        cfg.floor_margin_min, cfg.floor_margin))
            self.stamp = stamp
        if self.margin is None or stamp - self.stamp > cfg.floor_tof_hold_s:
            return float(cfg.floor_margin)
        return self.margin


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
        if dx or dy:
            self.history = shift_window(self.history, dx, dy, 0)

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
        ok[inside] = self.accepted(rows[inside], cols[inside])
        return ok

    def accepted(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Whether each window cell (rows, cols) was hit in at least k of the last n updates
        (as of the last :meth:`filter`)."""
        return self._popcount[self.history[rows, cols]] >= self.k
