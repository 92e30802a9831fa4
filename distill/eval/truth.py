"""Truth metrics of the replay harness (``distill run``): a costmap scored against what its
sensors could have seen.

Harness code around the runtime (NumPy and OpenCV only); the runtime never imports it, and
:func:`distill.eval.replay.replay` calls it per frame only when the source has truth
(the jitter split needs no truth and runs always). Per frame and configuration, on the
costmap window:

- **observable recall**: the true obstacle cells that a sensor of the configuration could
  see this frame (:func:`observable`): inside its field of view, closer than the marking
  range, and in line of sight, found by casting rays on the window's true grid (the first
  blocking cell of a ray is seen, the cells behind it are not). The LiDAR (``use_lidar``)
  sees through glass and, with a scene's truth, only what crosses its scan plane; the
  camera (``use_tof`` or ``use_learned``) sees glass cells and through them.
- **seen recall**: the same over the true cells that any sensor of the robot could see
  (the LiDAR's and the camera's together, whatever the configuration uses): one
  denominator for every configuration, so its ratio between configurations is how much
  more of the visible world one puts in its costmap.
- **precision within one cell**: the share of lethal cells at Chebyshev distance <= 1 of a
  true cell (a hit that lands one cell off).
- **false obstacles** (:func:`decompose`): every false lethal cell (lethal, not true) gets
  one source, one class and one cause, so each split adds up to the false cells; a
  persisted cell (nothing marked it this frame) takes the class and cause of the frame
  that last marked it from a per-configuration record (:class:`MarkRecord`).
- **jitter split** (:func:`jitter_split`): the cells that changed between two frames,
  split into the robot's motion (a cell entered or left the window or the sensors'
  coverage) and flicker (covered in both frames, toggled anyway).

Degraded modes: a frame store's ``map.pgm`` has no materials, so every true cell is opaque
to both sensors and the LiDAR's line of sight uses the band occupancy instead of its scan
plane (:attr:`SceneTruth.mode` ``"opaque"``); a frame without true depth has no
``beyond_range`` / ``depth_edge`` causes, one without labels only ``unlabelled`` classes.
See docs/runtime.md, "Truth metrics".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from distill.core.classes import CLASSES, IGNORE_INDEX, PERSON
from distill.core.errors import InputError
from distill.data.occupancy_map import OccupancyMap
from distill.data.true_occupancy import Grid, in_band, rasterise_circles, true_grid
from distill.runtime.costmap import LETHAL, shift_window
from distill.runtime.fuse import SOURCE_LEARNED, SOURCE_TOF

NEAR_M = 0.3       # a false depth cell this close to a true obstacle is misplaced, not invented
EDGE_PX = 2        # depth_edge: a pixel within this many depth-grid pixels of a discontinuity
EDGE_REL = 0.05    # ... where inverse depth breaks from a plane by this share of itself
BAND = (0.05, 2.0)  # the costmap's height band (the store's map and the moving objects)
_CELL_EPS = 1e-6   # the costmap's lattice tolerance (distill.runtime.costmap)

SOURCES = ("lidar", "tof", "learned", "persisted")
CLASS_KEYS = (*CLASSES, "unlabelled", "lidar", "persisted")
CAUSES = ("lidar", "beyond_range", "depth_edge", "misplaced", "hallucinated", "moved",
          "persisted")
PERSISTED_ORIGINS = ("lidar", "tof", "learned", "unrecorded")   # who last marked a persisted cell
_UNLABELLED = len(CLASSES)


# ---------------------------------------------------------------------------------------------
# What the truth knows


@dataclass
class SceneTruth:
    """The true occupancy of a source's world, with what each sensor can see through.

    ``band``: true occupancy in the height band (what precision and recall count).
    ``opaque``: the same without glass (None: every true cell is opaque).
    ``lidar_plane``: the opaque occupancy at the LiDAR's height (None: the band is used).
    """

    band: OccupancyMap
    opaque: OccupancyMap | None = None
    lidar_plane: OccupancyMap | None = None
    lidar_height: float | None = None
    height_band: tuple[float, float] = BAND

    @property
    def mode(self) -> str:
        """``scene`` (glass and the scan plane known) or ``opaque`` (degraded)."""
        return "scene" if self.opaque is not None else "opaque"

    @property
    def note(self) -> str:
        if self.mode == "scene":
            return ("truth from the scene: glass is transparent to the LiDAR and seen by the "
                    f"camera; the LiDAR sees what crosses its scan plane "
                    f"({self.lidar_height:.2f} m)")
        return ("degraded: the map has no materials, so every true cell is opaque to both "
                "sensors and the LiDAR's line of sight uses the band occupancy, not its scan "
                "plane")

    @classmethod
    def from_scene(cls, scene: Any, band: tuple[float, float], lidar_height: float,
                   resolution: float = 0.05) -> SceneTruth:
        """A synthetic scene's truth: the static maps with and without its transparent
        primitives, and the opaque map at the LiDAR's height."""
        from distill.data.synthetic.materials import TABLE
        from distill.data.synthetic.occupancy import static_map

        band = (float(band[0]), float(band[1]))
        kb = ~TABLE.transparent[np.asarray(scene.box_material, np.int64)]
        kc = ~TABLE.transparent[np.asarray(scene.cyl_material, np.int64)]
        opaque = replace(scene, box_min=scene.box_min[kb], box_max=scene.box_max[kb],
                         box_material=scene.box_material[kb], box_class=scene.box_class[kb],
                         cyl=scene.cyl[kc], cyl_material=scene.cyl_material[kc],
                         cyl_class=scene.cyl_class[kc])
        h = float(lidar_height)
        return cls(static_map(scene, resolution, band), static_map(opaque, resolution, band),
                   static_map(opaque, resolution, (h, h)), h, band)


@dataclass
class FrameTruth:
    """The truth on one costmap window (rows index +y, columns +x)."""

    origin_cell: tuple[int, int]   # world lattice (x, y) of cell (0, 0)
    resolution: float
    truth: np.ndarray          # (h, w) bool: true occupancy in the band
    near1: np.ndarray          # a true cell within Chebyshev distance 1
    dist: np.ndarray           # metres to the nearest true cell (inf without any)
    camera_block: np.ndarray   # cells that stop the camera's line of sight (opaque)
    lidar_block: np.ndarray    # cells that stop the LiDAR and that it sees
    person_near1: np.ndarray | None = None   # a true person (a moving object of class
                                             # person) within Chebyshev distance 1

    @property
    def shape(self) -> tuple[int, int]:
        return self.truth.shape


def frame_truth(st: SceneTruth, moving: np.ndarray | None, origin_cell: tuple[int, int],
                shape: tuple[int, int], resolution: float) -> FrameTruth:
    """The truth of the window whose cell (0, 0) is lattice cell ``origin_cell``."""
    r = resolution
    ox, oy = origin_cell[0] * r, origin_cell[1] * r
    grid = Grid((ox, oy), tuple(shape), r)
    truth = true_grid(st.band, moving, grid, st.height_band)
    pad = true_grid(st.band, moving, Grid((ox - r, oy - r), (shape[0] + 2, shape[1] + 2), r),
                    st.height_band)
    near1 = _dilate1(pad)
    person = None
    if moving is not None and len(moving):
        people = moving[(moving[:, 1] == PERSON)
                        & in_band(moving[:, 5], moving[:, 6], st.height_band)]
        person = _dilate1(rasterise_circles(Grid((ox - r, oy - r), (shape[0] + 2,
                                                                    shape[1] + 2), r),
                                            people[:, 2:4], people[:, 4]))
    dist = cv2.distanceTransform((~truth).astype(np.uint8), cv2.DIST_L2,
                                 cv2.DIST_MASK_PRECISE) * r if truth.any() \
        else np.full(truth.shape, np.inf, np.float32)
    cam = truth if st.opaque is None else true_grid(st.opaque, moving, grid, st.height_band)
    if st.lidar_plane is None:
        lidar = cam
    else:
        h = float(st.lidar_height)
        lidar = true_grid(st.lidar_plane, moving, grid, (h, h))
    return FrameTruth((int(origin_cell[0]), int(origin_cell[1])), r, truth, near1,
                      dist.astype(np.float32), cam, lidar, person)


def _dilate1(pad: np.ndarray) -> np.ndarray:
    """The cells of a grid padded by one cell that have a True cell within Chebyshev
    distance 1, unpadded."""
    return cv2.dilate(pad.astype(np.uint8), np.ones((3, 3), np.uint8))[1:-1, 1:-1] > 0


# ---------------------------------------------------------------------------------------------
# Sensors: where they are, what they cover and what they see


@dataclass
class Sensor:
    """A sensor's footprint on the ground plane: position and angular range (world)."""

    name: str                 # "lidar" | "camera"
    xy: tuple[float, float]   # world position
    start: float              # world yaw where its angular range starts (rad)
    span: float               # angular extent counter-clockwise (rad); 2 pi: all round

    @property
    def full(self) -> bool:
        return self.span >= 2 * math.pi - 1e-9


def _yaw_of(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def lidar_sensor(frame: Any) -> Sensor | None:
    """The LiDAR of a :class:`RuntimeFrame` (None without a scan or its description); its
    position as the pipeline computes it, its range the scan's beams +- half a step."""
    L = frame.lidar
    if L is None or frame.scan is None:
        return None
    x, y, yaw = frame.pose
    c, s = math.cos(yaw), math.sin(yaw)
    Tl = np.asarray(L.T_base_lidar)
    lx, ly = Tl[0, 3], Tl[1, 3]
    n = int(np.asarray(frame.scan).reshape(-1).size)
    inc = float(L.angle_increment)
    a0, a1 = float(L.angle_min), float(L.angle_min) + inc * (n - 1)
    lo, hi = min(a0, a1) - abs(inc) / 2, max(a0, a1) + abs(inc) / 2
    return Sensor("lidar", (float(x + c * lx - s * ly), float(y + s * lx + c * ly)),
                  float(yaw + _yaw_of(Tl) + lo), float(min(hi - lo, 2 * math.pi)))


def camera_sensor(frame: Any, shape: tuple[int, int]) -> Sensor:
    """The depth camera: its ground-plane angular range is that of the rays through the
    left and right image columns (every row, so a pitched camera's wider bottom rows count)."""
    x, y, yaw = frame.pose
    c, s = math.cos(yaw), math.sin(yaw)
    K = np.asarray(frame.K, np.float64)
    T = np.asarray(frame.T_base_camera, np.float64)
    h, w = shape
    v = np.arange(h, dtype=np.float64)
    u = np.r_[np.zeros(h), np.full(h, w - 1.0)]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (np.r_[v, v] - K[1, 2]) / K[1, 1],
                     np.ones_like(u)], 1) @ T[:3, :3].T
    axis = math.atan2(T[1, 2], T[0, 2])
    rel = np.angle(np.exp(1j * (np.arctan2(rays[:, 1], rays[:, 0]) - axis)))
    cam = T[:3, 3]
    return Sensor("camera", (float(x + c * cam[0] - s * cam[1]), float(y + s * cam[0]
                                                                          + c * cam[1])),
                  float(yaw + axis + rel.min()), float(rel.max() - rel.min()))


def _cells_of(px: np.ndarray, py: np.ndarray, origin_cell: tuple[int, int], res: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """Window (row, col) of world points, on the costmap's lattice."""
    col = np.floor(px / res + _CELL_EPS).astype(np.int64) - origin_cell[0]
    row = np.floor(py / res + _CELL_EPS).astype(np.int64) - origin_cell[1]
    return row, col


def visible(block: np.ndarray, sensor: Sensor, origin_cell: tuple[int, int], res: float,
            max_range: float) -> np.ndarray:
    """Cells a sensor's rays reach closer than ``max_range``, up to and including the first
    ``block`` cell of each ray (the cells behind it are hidden). Rays are a quarter cell
    apart at ``max_range`` and sampled every quarter cell, so every face cell of a wall at
    that range is hit; the sensor's own cell never blocks."""
    h, w = block.shape
    step = res / 4
    t = (np.arange(int(math.ceil(max_range / step))) + 0.5) * step
    t = t[t < max_range]
    n = max(8, int(math.ceil(sensor.span / (step / max_range))))
    ang = sensor.start + (np.arange(n) + 0.5) * (sensor.span / n)
    px = sensor.xy[0] + np.cos(ang)[:, None] * t[None]
    py = sensor.xy[1] + np.sin(ang)[:, None] * t[None]
    row, col = _cells_of(px, py, origin_cell, res)
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    srow, scol = _cells_of(np.array([sensor.xy[0]]), np.array([sensor.xy[1]]), origin_cell,
                           res)
    blocked = np.zeros(row.shape, bool)
    blocked[inside] = block[row[inside], col[inside]]
    blocked &= ~((row == srow[0]) & (col == scol[0]))
    first = np.where(blocked.any(1), blocked.argmax(1), t.size)
    seen = inside & (np.arange(t.size)[None] <= first[:, None])
    out = np.zeros(h * w, bool)
    out[row[seen] * w + col[seen]] = True
    return out.reshape(h, w)


def coverage(sensor: Sensor, origin_cell: tuple[int, int], shape: tuple[int, int],
             res: float, reach: float) -> np.ndarray:
    """Cells the sensor can change this frame: its angular range within ``reach`` (cell
    centres within reach plus a cell), widened by one cell for the rasterised rays."""
    h, w = shape
    cx = (origin_cell[0] + np.arange(w) + 0.5) * res - sensor.xy[0]
    cy = (origin_cell[1] + np.arange(h) + 0.5) * res - sensor.xy[1]
    dx, dy = np.meshgrid(cx, cy)
    m = np.hypot(dx, dy) <= reach + res
    if not sensor.full:
        m &= np.mod(np.arctan2(dy, dx) - sensor.start, 2 * math.pi) <= sensor.span
    return cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


def footprint(robot_xy: tuple[float, float], radius: float, origin_cell: tuple[int, int],
              shape: tuple[int, int], res: float) -> np.ndarray:
    """Cells the costmap's footprint clearing can free (centres within radius + a cell)."""
    h, w = shape
    cx = (origin_cell[0] + np.arange(w) + 0.5) * res - robot_xy[0]
    cy = (origin_cell[1] + np.arange(h) + 0.5) * res - robot_xy[1]
    return cy[:, None] ** 2 + cx[None, :] ** 2 <= (radius + res) ** 2


def observable(ft: FrameTruth, lidar: Sensor | None, camera: Sensor | None,
               lidar_range: float, camera_range: float) -> np.ndarray:
    """True cells some given sensor could see this frame: the LiDAR's first opaque cell
    (at its scan plane) along each ray, glass neither blocking nor seen; the camera's first
    opaque cell and every glass cell before it."""
    out = np.zeros(ft.shape, bool)
    if lidar is not None:
        out |= visible(ft.lidar_block, lidar, ft.origin_cell, ft.resolution, lidar_range) \
            & ft.lidar_block
    if camera is not None:
        out |= visible(ft.camera_block, camera, ft.origin_cell, ft.resolution, camera_range)
    return out & ft.truth


# ---------------------------------------------------------------------------------------------
# Scores


def score(lethal: np.ndarray, ft: FrameTruth, obs: np.ndarray | None,
          seen: np.ndarray | None = None) -> dict[str, float]:
    """Precision (exact, within one cell), recall (whole window; of ``obs``, the true cells
    the configuration's own sensors could see; of ``seen``, those any sensor of the robot
    could see) and the false cells of one frame's lethal mask; NaN where a ratio has
    nothing to count."""
    n = int(lethal.sum())
    hit = int((lethal & ft.truth).sum())
    nt = int(ft.truth.sum())
    out = {"precision": hit / n if n else math.nan,
           "precision_1cell": int((lethal & ft.near1).sum()) / n if n else math.nan,
           "recall": hit / nt if nt else math.nan,
           "false_cells": float(n - hit), "truth_cells": float(nt)}
    if obs is not None:
        no = int(obs.sum())
        out["recall_observable"] = int((lethal & obs).sum()) / no if no else math.nan
        out["observable_cells"] = float(no)
    if seen is not None:
        ns = int(seen.sum())
        out["recall_seen"] = int((lethal & seen).sum()) / ns if ns else math.nan
        out["seen_cells"] = float(ns)
    return out


def person_scores(lethal: np.ndarray, labelled: np.ndarray, person_near1: np.ndarray
                  ) -> dict[str, float]:
    """How well a class-aware costmap knows its people (a person takes the largest
    inflation radius): ``person_precision``, the share of the lethal cells it labels person
    that lie within one cell of a true person; ``person_recall``, the share of the lethal
    cells within one cell of a true person that it labels person; ``person_cells``, the
    lethal cells labelled person. NaN where a ratio has nothing to count."""
    lab = lethal & labelled
    near = lethal & person_near1
    n, m = int(lab.sum()), int(near.sum())
    hit = int((lab & person_near1).sum())
    return {"person_precision": hit / n if n else math.nan,
            "person_recall": hit / m if m else math.nan, "person_cells": float(n)}


def depth_edges(depth: np.ndarray, rel: float = EDGE_REL, radius: int = EDGE_PX
                ) -> np.ndarray:
    """Pixels within ``radius`` pixels of a true depth discontinuity: where inverse depth,
    which is affine in the pixel coordinates on any plane, has a second difference (along
    u or v, three valid pixels) above ``rel`` times itself. Planes (a floor at any angle)
    have none; creases between planes stay well below it inside the marking range."""
    z = np.asarray(depth, np.float32)
    valid = np.isfinite(z) & (z > 0)
    inv = np.where(valid, 1.0 / np.where(valid, z, 1.0), 0.0).astype(np.float32)
    e = np.zeros(z.shape, bool)
    ok = valid[:, :-2] & valid[:, 1:-1] & valid[:, 2:]
    d2 = np.abs(inv[:, :-2] - 2 * inv[:, 1:-1] + inv[:, 2:])
    e[:, 1:-1] |= ok & (d2 > rel * inv[:, 1:-1])
    ok = valid[:-2] & valid[1:-1] & valid[2:]
    d2 = np.abs(inv[:-2] - 2 * inv[1:-1] + inv[2:])
    e[1:-1] |= ok & (d2 > rel * inv[1:-1])
    k = 2 * int(radius) + 1
    return cv2.dilate(e.astype(np.uint8), np.ones((k, k), np.uint8)) > 0


@dataclass
class Marks:
    """What marked the window's cells this frame, re-derived as the costmap marks them."""

    lidar: np.ndarray    # (h, w) bool: cells a LiDAR hit marked
    rows: np.ndarray     # (M,) window cell of every marking depth point
    cols: np.ndarray
    source: np.ndarray   # (M,) SOURCE_TOF | SOURCE_LEARNED
    cls: np.ndarray      # (M,) true class of its pixel (0..5), 6 = unlabelled
    cause: np.ndarray    # (M,) 0 beyond_range, 1 depth_edge, 2 neither

    @property
    def depth(self) -> np.ndarray:
        m = np.zeros(self.lidar.shape, bool)
        m[self.rows, self.cols] = True
        return m


def marks(res: Any, frame: Any, costmap: Any, max_range: float, use_lidar: bool,
          gt: np.ndarray | None = None, edges: np.ndarray | None = None) -> Marks:
    """The cells each sensor marked in ``res`` (a StepResult of ``frame``), with the same
    arithmetic as the pipeline and the costmap (points in world coordinates relative to the
    sensor, strictly closer than ``max_range``, on the window of ``costmap`` after the
    step; learned points not in ``res.pending_cells``, which wait for persistence); per depth
    point its
    pixel's true class and cause from ``frame.labels``, the true depth ``gt`` and its
    ``edges``."""
    shape = res.costmap.shape
    x, y, yaw = frame.pose
    c, s = math.cos(yaw), math.sin(yaw)
    lidar = np.zeros(shape, bool)
    L = frame.lidar
    if use_lidar and L is not None and frame.scan is not None:
        Tl = np.asarray(L.T_base_lidar)
        lx, ly = Tl[0, 3], Tl[1, 3]
        sx, sy, syaw = x + c * lx - s * ly, y + s * lx + c * ly, yaw + _yaw_of(Tl)
        r = np.asarray(frame.scan, np.float64).reshape(-1)
        a = float(syaw) + L.angle_min + L.angle_increment * np.arange(r.size)
        hit = np.isfinite(r) & (r >= L.range_min) & (r <= L.range_max)
        p = np.stack([float(sx) + r[hit] * np.cos(a[hit]), float(sy) + r[hit] * np.sin(a[hit])],
                     1)
        d = p - np.array([float(sx), float(sy)])
        near = d[:, 0] ** 2 + d[:, 1] ** 2 < max_range ** 2
        rows, cols, inside = costmap.world_to_cell(p[near])
        lidar[rows[inside], cols[inside]] = True
    cloud = res.cloud
    empty = np.zeros(0, np.int64)
    if cloud is None or not len(cloud) or res.cloud_source is None:
        return Marks(lidar, empty, empty, empty.astype(np.uint8), empty, empty)
    world = np.stack([x + c * cloud[:, 0] - s * cloud[:, 1],
                      y + s * cloud[:, 0] + c * cloud[:, 1]], 1)
    cam = np.asarray(frame.T_base_camera)[:3, 3]
    origin = np.array([x + c * cam[0] - s * cam[1], y + s * cam[0] + c * cam[1]])
    p = np.asarray(world, np.float64)
    d = p - origin
    near = d[:, 0] ** 2 + d[:, 1] ** 2 < max_range ** 2
    rows, cols, inside = costmap.world_to_cell(p[near])
    pending = getattr(res, "pending_cells", None)
    if pending is not None:   # learned points of cells that wait for persistence only clear
        learned = np.asarray(res.cloud_source)[near] == SOURCE_LEARNED
        inside = inside.copy()
        inside[inside] &= ~(learned[inside] & pending[rows[inside], cols[inside]])
    sel = np.flatnonzero(near)[inside]
    src = np.asarray(res.cloud_source)[sel]
    cls = np.full(sel.size, _UNLABELLED, np.int64)
    cause = np.full(sel.size, 2, np.int64)
    if res.cloud_pixel is not None and (frame.labels is not None or gt is not None):
        k = int(res.grid_stride)
        full = _full_shape(frame, gt)
        ww = -(-full[1] // k)
        pix = np.asarray(res.cloud_pixel, np.int64)[sel]
        v, u = (pix // ww) * k, (pix % ww) * k
        if frame.labels is not None:
            lab = np.asarray(frame.labels)[v, u].astype(np.int64)
            cls = np.where((lab < len(CLASSES)) & (lab != IGNORE_INDEX), lab, _UNLABELLED)
        if gt is not None:
            g = np.asarray(gt, np.float64)[v, u]
            K = np.asarray(frame.K, np.float64)
            R = np.asarray(frame.T_base_camera, np.float64)[:3, :3]
            ray = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1],
                            np.ones(u.size)], 1) @ R.T
            beyond = (g > 0) & np.isfinite(g) & (g * np.hypot(ray[:, 0], ray[:, 1])
                                                  >= max_range)
            edge = edges[v, u] if edges is not None else np.zeros(u.size, bool)
            cause = np.where(beyond, 0, np.where(edge, 1, 2))
    return Marks(lidar, rows[inside], cols[inside], src.astype(np.uint8), cls, cause)


def _full_shape(frame: Any, gt: np.ndarray | None) -> tuple[int, int]:
    for a in (frame.tof, frame.labels, gt, frame.rgb):
        if a is not None:
            return tuple(np.asarray(a).shape[:2])
    raise InputError("truth: the frame has no image to size the depth grid")


@dataclass
class FalseCells:
    """Every false lethal cell of a frame with one source, class and cause (codes index
    :data:`SOURCES`, :data:`CLASS_KEYS`, :data:`CAUSES`); ``origin`` (codes index
    :data:`PERSISTED_ORIGINS`) is, for a persisted cell, the source of the frame that last
    marked it (``unrecorded`` without a record), for the others their own source."""

    rows: np.ndarray
    cols: np.ndarray
    source: np.ndarray
    cls: np.ndarray
    cause: np.ndarray
    origin: np.ndarray

    def counts(self) -> dict[str, dict[str, float]]:
        def tally(codes: np.ndarray, keys: tuple[str, ...]) -> dict[str, float]:
            b = np.bincount(codes, minlength=len(keys))
            return {k: float(b[i]) for i, k in enumerate(keys)}
        per = self.source == SOURCES.index("persisted")
        return {"false_by_source": tally(self.source, SOURCES),
                "false_by_class": tally(self.cls, CLASS_KEYS),
                "false_by_cause": tally(self.cause, CAUSES),
                "persisted_by_source": tally(self.origin[per], PERSISTED_ORIGINS)}


class MarkRecord:
    """Per cell of one configuration's costmap window (on the world lattice, shifted with
    the window as :meth:`RollingCostmap.update_origin` shifts the layer): the source, class
    and cause (codes of :data:`SOURCES`, :data:`CLASS_KEYS`, :data:`CAUSES`; -1 = none) of
    the last frame whose points marked it. Harness state (one per configuration of a
    replay): a persisted false cell, which nothing marks this frame, reports the
    attribution of its last marking. Cells entering the window start unrecorded."""

    def __init__(self) -> None:
        self.origin: tuple[int, int] | None = None
        self.codes: np.ndarray | None = None     # (3, h, w) int8: source, class, cause

    def shift(self, origin_cell: tuple[int, int], shape: tuple[int, int]) -> None:
        origin = (int(origin_cell[0]), int(origin_cell[1]))
        h, w = shape
        if self.codes is None or self.codes.shape[1:] != (h, w):
            self.codes = np.full((3, h, w), -1, np.int8)
            self.origin = origin
            return
        dx, dy = origin[0] - self.origin[0], origin[1] - self.origin[1]
        self.origin = origin
        if dx or dy:
            self.codes = shift_window(self.codes, dx, dy, -1)

    def get(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.codes.reshape(3, -1)[:, flat].astype(np.int64)
        return c[0], c[1], c[2]

    def put(self, flat: np.ndarray, source: np.ndarray, cls: np.ndarray, cause: np.ndarray
            ) -> None:
        c = self.codes.reshape(3, -1)
        c[0, flat], c[1, flat], c[2, flat] = source, cls, cause


def decompose(lethal: np.ndarray, ft: FrameTruth, mk: Marks, near_m: float = NEAR_M,
              record: MarkRecord | None = None) -> FalseCells:
    """The false lethal cells (lethal, not true), each attributed once.

    Source: the LiDAR when a LiDAR hit marked the cell this frame, else the ToF, else
    learned depth (the points' ``cloud_source``), else ``persisted`` (no point marked it:
    an earlier mark not cleared yet). Class and cause come from the points of that source
    in the cell (majority; ties go to the earlier key): the true class of their pixels, and
    ``beyond_range`` (the true surface is beyond the marking range), ``depth_edge`` (the
    pixel is near a true depth discontinuity) or, for the rest, ``misplaced`` (the cell is
    within ``near_m`` of a true obstacle) or ``hallucinated``. LiDAR cells have class and
    cause ``lidar``.

    Persisted cells: with a ``record`` (the configuration's :class:`MarkRecord`, shifted
    here to the window of ``ft`` and then updated with every cell marked this frame) they
    get the class and cause of the frame that last marked them, and cause ``moved`` where
    that cell was a true obstacle then (a moving object has left it); without one, or for
    cells marked before the record began, class and cause ``persisted``.
    """
    h, w = lethal.shape
    truth = ft.truth.reshape(-1)
    false = lethal & ~ft.truth
    flat = mk.rows * w + mk.cols
    tof = np.zeros(h * w, bool)
    tof[flat[mk.source == SOURCE_TOF]] = True
    learned = np.zeros(h * w, bool)
    learned[flat[mk.source == SOURCE_LEARNED]] = True
    lid = mk.lidar.reshape(-1)
    src = np.where(lid, 0, np.where(tof, 1, np.where(learned, 2, 3)))
    # every cell marked this frame: its class and cause from the points of its own source
    mi = np.flatnonzero(src < 3)
    code = np.where(mk.source == SOURCE_TOF, 1, 2)
    keep = src[flat] == code
    fk = flat[keep]
    nc = len(CLASSES) + 1
    cls_n = np.bincount(fk * nc + mk.cls[keep], minlength=h * w * nc).reshape(h * w, nc)
    cause_n = np.bincount(fk * 3 + mk.cause[keep], minlength=h * w * 3).reshape(h * w, 3)
    mcls = cls_n[mi].argmax(1)
    mcause = cause_n[mi].argmax(1)             # 0 beyond_range, 1 depth_edge, 2 neither
    near = ft.dist.reshape(-1)[mi] <= near_m
    mcause = np.where(mcause == 0, 1, np.where(mcause == 1, 2, np.where(near, 3, 4)))
    ml = src[mi] == 0
    mcls = np.where(ml, CLASS_KEYS.index("lidar"), mcls)
    mcause = np.where(ml, CAUSES.index("lidar"), mcause)
    acls = np.full(h * w, -1, np.int64)
    acause = np.full(h * w, -1, np.int64)
    acls[mi], acause[mi] = mcls, mcause
    fi = np.flatnonzero(false.reshape(-1))
    fsrc = src[fi]
    fcls, fcause, origin = acls[fi], acause[fi], fsrc.copy()
    per = fsrc == 3
    pcls = np.full(int(per.sum()), CLASS_KEYS.index("persisted"), np.int64)
    pcause = np.full(int(per.sum()), CAUSES.index("persisted"), np.int64)
    porigin = np.full(int(per.sum()), PERSISTED_ORIGINS.index("unrecorded"), np.int64)
    if record is not None:
        record.shift(ft.origin_cell, (h, w))
        rs, rc, ru = record.get(fi[per])
        has = rs >= 0
        pcls, pcause, porigin = (np.where(has, rc, pcls), np.where(has, ru, pcause),
                                 np.where(has, rs, porigin))
        # what a later frame reads: a cell true when marked is a moving object's cell
        record.put(mi, src[mi], mcls, np.where(truth[mi], CAUSES.index("moved"), mcause))
    fcls[per], fcause[per], origin[per] = pcls, pcause, porigin
    return FalseCells(fi // w, fi % w, fsrc, fcls, fcause, origin)


def jitter_split(now: set, prev: set, window_now: tuple[tuple[int, int], tuple[int, int]],
                 window_prev: tuple[tuple[int, int], tuple[int, int]],
                 cover_now: np.ndarray, cover_prev: np.ndarray) -> dict[str, int]:
    """The lethal cells that changed between two frames (global (row, col) lattice cells),
    split: ``motion`` (in one window only, or covered in one frame only), ``flicker``
    (in both windows and covered in both) and ``other`` (in both windows, covered in
    neither: nothing should change there; kept apart to show it stays 0). A window is
    (origin_cell (x, y), shape); ``cover_*`` are the sensors' coverage on their window."""
    changed = now ^ prev
    if not changed:
        return {"motion": 0, "flicker": 0, "other": 0}
    rc = np.asarray(list(changed), np.int64).reshape(-1, 2)

    def on(window, cover):
        (ox, oy), (h, w) = window
        r, c = rc[:, 0] - oy, rc[:, 1] - ox
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        cov = np.zeros(len(rc), bool)
        cov[inside] = cover[r[inside], c[inside]]
        return inside, cov

    in_now, cov_now = on(window_now, cover_now)
    in_prev, cov_prev = on(window_prev, cover_prev)
    both = in_now & in_prev
    flicker = both & cov_now & cov_prev
    other = both & ~cov_now & ~cov_prev
    return {"motion": int(len(rc) - flicker.sum() - other.sum()),
            "flicker": int(flicker.sum()), "other": int(other.sum())}


# ---------------------------------------------------------------------------------------------
# One frame, every configuration


class FrameScorer:
    """Per frame, what the configurations share: the sensors, their coverage and, with
    truth, the window's truth and what each sensor sees (each computed once per window)."""

    def __init__(self, frame: Any, scene_truth: SceneTruth | None = None,
                 moving: np.ndarray | None = None, gt: np.ndarray | None = None):
        self.frame, self.st, self.moving, self.gt = frame, scene_truth, moving, gt
        self.lidar = lidar_sensor(frame)
        self.edges = depth_edges(gt) if gt is not None and scene_truth is not None else None
        self._camera: Sensor | None = None
        self._cache: dict[tuple, Any] = {}

    def _get(self, key: tuple, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    @property
    def camera(self) -> Sensor:
        if self._camera is None:
            self._camera = camera_sensor(self.frame, _full_shape(self.frame, self.gt))
        return self._camera

    def sensors(self, cfg: Any) -> tuple[Sensor | None, Sensor | None]:
        """(LiDAR, camera) of a configuration (None where it has none)."""
        return (self.lidar if cfg.use_lidar else None,
                self.camera if (cfg.use_tof or cfg.use_learned) else None)

    @staticmethod
    def _window(pipe: Any) -> tuple[tuple[int, int], tuple[int, int], float]:
        return (tuple(pipe.costmap.origin_cell), tuple(pipe.costmap.layer.shape),
                float(pipe.cfg.costmap.resolution))

    def cover(self, pipe: Any) -> np.ndarray:
        """The cells a sensor of ``pipe``'s configuration can change this frame: each one's
        angular range within the clearing reach (the larger of the marking and the ray
        tracing range), and the robot's footprint."""
        oc, shape, res = self._window(pipe)
        cm = pipe.cfg.costmap
        reach = max(cm.obstacle_max_range, cm.raytrace_max_range)
        m = self._get(("footprint", oc, shape, res, cm.footprint_radius), lambda: footprint(
            self.frame.pose[:2], cm.footprint_radius, oc, shape, res))
        for s in self.sensors(pipe.cfg):
            if s is not None:
                m = m | self._get(("cover", s.name, oc, shape, res, reach),
                                  lambda s=s: coverage(s, oc, shape, res, reach))
        return m

    def truth(self, pipe: Any) -> FrameTruth:
        oc, shape, res = self._window(pipe)
        return self._get(("truth", oc, shape, res), lambda: frame_truth(
            self.st, self.moving, oc, shape, res))

    def observable(self, pipe: Any) -> np.ndarray:
        ft = self.truth(pipe)
        oc, shape, res = self._window(pipe)
        rng = float(pipe.cfg.costmap.obstacle_max_range)
        lidar, camera = self.sensors(pipe.cfg)
        out = np.zeros(shape, bool)
        if lidar is not None:
            lr = min(rng, float(self.frame.lidar.range_max))
            out = out | self._get(("obs", "lidar", oc, shape, res, lr),
                                  lambda: observable(ft, lidar, None, lr, rng))
        if camera is not None:
            out = out | self._get(("obs", "camera", oc, shape, res, rng),
                                  lambda: observable(ft, None, camera, rng, rng))
        return out

    def seen(self, pipe: Any) -> np.ndarray:
        """True cells that any sensor of the robot (the LiDAR and the camera, whichever the
        configuration uses) could see this frame, on ``pipe``'s window: the same cells for
        every configuration whose window and marking range are the same."""
        ft = self.truth(pipe)
        oc, shape, res = self._window(pipe)
        rng = float(pipe.cfg.costmap.obstacle_max_range)
        out = np.zeros(shape, bool)
        if self.lidar is not None:
            lr = min(rng, float(self.frame.lidar.range_max))
            out = out | self._get(("obs", "lidar", oc, shape, res, lr),
                                  lambda: observable(ft, self.lidar, None, lr, rng))
        if self._has_camera:
            camera = self.camera
            out = out | self._get(("obs", "camera", oc, shape, res, rng),
                                  lambda: observable(ft, None, camera, rng, rng))
        return out

    @property
    def _has_camera(self) -> bool:
        f = self.frame
        return any(a is not None for a in (f.tof, f.labels, self.gt, f.rgb))

    def metrics(self, res: Any, pipe: Any, record: MarkRecord | None = None
                ) -> dict[str, float]:
        """The truth metrics of one configuration's step (flat keys; the splits as
        ``false_by_source.lidar`` ...); ``record``: the configuration's
        :class:`MarkRecord`, which attributes its persisted false cells."""
        ft = self.truth(pipe)
        lethal = res.costmap == LETHAL
        out = score(lethal, ft, self.observable(pipe), self.seen(pipe))
        mk = marks(res, self.frame, pipe.costmap, float(pipe.cfg.costmap.obstacle_max_range),
                   bool(pipe.cfg.use_lidar), self.gt, self.edges)
        for group, d in decompose(lethal, ft, mk, record=record).counts().items():
            out.update({f"{group}.{k}": v for k, v in d.items()})
        if getattr(pipe.cfg, "class_aware", False) and ft.person_near1 is not None:
            out.update(person_scores(lethal, pipe.costmap.classes == PERSON, ft.person_near1))
        return out
