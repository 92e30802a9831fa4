"""A Nav2-style rolling local costmap: obstacle layer, inflation and OccupancyGrid output.

Conventions (the same as ``nav2_costmap_2d`` and ``nav_msgs/OccupancyGrid``):

* The window is world-aligned. ``layer[row, col]``: **rows index +y, columns index +x**;
  cell (row, col) covers ``x in [ox + col*res, ox + (col+1)*res)`` and
  ``y in [oy + row*res, oy + (row+1)*res)``, where ``(ox, oy)`` is the world position of the
  corner of cell (0, 0) (the OccupancyGrid origin). A point 1 m in +x of the robot is right of
  the centre column, a point 1 m in +y is at a larger row index.
* The origin is always a whole number of cells (``origin_cell * res``), so every window lies on
  one world lattice and a shift moves content by whole cells. A world coordinate belongs to
  lattice cell ``floor(x / res + 1e-6)``: the tiny tolerance keeps points that sit on a cell
  edge (0.15 / 0.05 = 2.9999999999999996) in the cell they name.
* The robot is in cell ``(height_cells // 2, width_cells // 2)``.
* Costs: 0 free, 1..252 inflated, 253 inscribed, 254 lethal, 255 no information.

The obstacle layer holds only 0 (free), 254 (lethal) and 255 (unknown; only with
``track_unknown``). Per :meth:`RollingCostmap.update`: re-centre the window, clear along every
clearing ray (Nav2's Bresenham: :mod:`distill.runtime.raytrace`), mark every marking point
within ``obstacle_max_range``, then free the robot footprint. Marks persist until a later ray
of their sensor passes through them.

:meth:`RollingCostmap.costs` combines the layer with inflation (:mod:`distill.runtime.inflation`)
by ``max``; an unknown (255) cell takes the inflation cost wherever that is > 0 (lethal,
inscribed or inflated), so it stays 255 only where no inflation applies. This is Nav2's
``inflate_unknown: true``; with Nav2's default (false) unknown cells only become 253 inside the
inscribed radius.

The rays, the scan and the footprint follow ``nav2_costmap_2d``'s obstacle layer rule for
rule, so that Nav2's own layers fed the node's clouds rebuild this layer cell for cell
(``tests/test_nav2_clouds.py``): a ray's end is moved onto the window's edge, the ray is
clipped in cells along its major axis and frees its last cell too (marking, after all
clearing, marks it again); each sensor's rays clear only that sensor's marks, as Nav2's
separate layers for the scan and for depth do (``lidar_clears_depth``); the footprint is the
16-point polygon of ``makeFootprintFromRadius`` filled by ``convexFillCells``. Marks of
``keep_classes`` are a layer of their own that no ray clears. Ours: points go to cells by
``floor(x / res + 1e-6)`` (Nav2 truncates ``(x - origin) / res``; the two differ only on a
cell's edge), and the marking distance is measured in the plane (Nav2's is 3D; the node's
marking cloud is pre-filtered, and the Nav2 params give Nav2 a longer range).

Inflation, the cost scale and the OccupancyGrid mapping live in :mod:`distill.runtime.inflation`,
the Bresenham rays and the ray table in :mod:`distill.runtime.raytrace`, the parameters in
:mod:`distill.runtime.costmap_config` and the footprint in :mod:`distill.runtime.footprint`
(split off to keep each module readable in one sitting); the names the first three define
are re-exported here, so imports from this module keep working. Imports numpy only (OpenCV
through the inflation; onboard runtime).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from distill.core.errors import InputError
from distill.runtime.costmap_config import CostmapConfig  # noqa: F401  (re-exported)
from distill.runtime.footprint import footprint_cells

# the inflation and ray-tracing modules' names, re-exported: they were defined here
from distill.runtime.inflation import (  # noqa: F401
    _OCCUPANCY_LUT,
    FREE_SPACE,
    INSCRIBED,
    LETHAL,
    MAX_NON_OBSTACLE,
    NO_INFORMATION,
    _check_mask,
    _cost_lut,
    _max_sq,
    _occupancy_lut,
    cell_radius,
    cost_table,
    inflation_costs,
    to_occupancy_grid,
)
from distill.runtime.raytrace import (  # noqa: F401
    _RAY_TABLE_MAX_CELLS,
    _first_per_key,
    _group_starts,
    _ray_cells,
    _ray_table,
    _RayTable,
    bresenham,
    bresenham_rays,
    clip_to_window,
    clipped_steps,
)

NO_CLASS = 255        # a cell without a semantic class (class-aware inflation)
SENSOR_LIDAR, SENSOR_DEPTH = 0, 1   # Observation.sensor: who marks and clears
KEPT = 1 << 2        # owner bit of a mark of a kept class (keep_classes): no ray clears it

_CELL_EPS = 1e-6  # cells: a coordinate on a cell edge goes to the cell it names

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


def shift_window(arr: np.ndarray, dx: int, dy: int, fill: Any) -> np.ndarray:
    """``arr`` (..., h, w) carried along with a window whose origin moves by (dx, dy) cells:
    ``new[..., r, c] = old[..., r + dy, c + dx]`` where both lie in the window, ``fill``
    elsewhere (everything, for a move of a whole window or more). The costmap's layers, the
    persistence history and the truth harness's mark record all move this way."""
    h, w = arr.shape[-2:]
    fresh = np.full_like(arr, fill)
    if abs(dx) < w and abs(dy) < h:
        dst = (..., slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx)))
        src = (..., slice(max(0, dy), h - max(0, -dy)), slice(max(0, dx), w - max(0, -dx)))
        fresh[dst] = arr[src]
    return fresh


# ---------------------------------------------------------------------------------------------
# The rolling costmap


@dataclass
class Observation:
    """One sensor reading in the world frame.

    ``points_xy`` (N, 2) end points; ``hit[i]`` says point i is an obstacle return (a clearing
    ray stops before its cell and it may be marked) rather than a no-return ray end (cleared
    all the way, never marked). ``mark``/``clear`` say which passes use this observation.
    """

    origin_xy: FloatArray
    points_xy: FloatArray
    hit: BoolArray
    mark: bool = True
    clear: bool = True
    classes: npt.NDArray[np.uint8] | None = None   # per point class id (255: none)
    sensor: int = SENSOR_LIDAR    # SENSOR_LIDAR | SENSOR_DEPTH (lidar_clears_depth=false
                                  # keeps depth marks from LiDAR clearing)

    def __post_init__(self) -> None:
        if self.sensor not in (SENSOR_LIDAR, SENSOR_DEPTH):
            raise InputError(f"sensor must be {SENSOR_LIDAR} (LiDAR) or {SENSOR_DEPTH} "
                             f"(depth), got {self.sensor!r}")
        self.origin_xy = np.asarray(self.origin_xy, np.float64).reshape(-1)
        self.points_xy = np.asarray(self.points_xy, np.float64).reshape(-1, 2)
        self.hit = np.asarray(self.hit, bool).reshape(-1)
        if self.classes is not None:
            self.classes = np.asarray(self.classes, np.uint8).reshape(-1)
            if self.classes.shape[0] != self.points_xy.shape[0]:
                raise InputError(f"classes has {self.classes.shape[0]} values for "
                                 f"{self.points_xy.shape[0]} points")
        if self.origin_xy.shape != (2,):
            raise InputError(f"origin_xy must have 2 values, got {self.origin_xy.shape}")
        if self.hit.shape[0] != self.points_xy.shape[0]:
            raise InputError(f"hit has {self.hit.shape[0]} values for "
                             f"{self.points_xy.shape[0]} points")


def _new_stats() -> dict[str, int]:
    return {"updates": 0, "points_marked": 0, "points_beyond_range": 0, "points_outside": 0,
            "rays_cleared": 0, "origins_outside": 0, "dropped_nonfinite": 0,
            "beams_out_of_range": 0, "window_resets": 0, "corridor_measured": 0}


class RollingCostmap:
    """A robot-centred, world-aligned obstacle layer with Nav2 clearing/marking semantics.

    ``layer`` (height, width) uint8 holds 0 free / 254 lethal / 255 unknown; ``origin_cell``
    is the world lattice index (x, y) of cell (0, 0), whose corner is at
    ``origin_cell * resolution``. The window starts centred on ``robot_xy`` and filled with
    :attr:`default_value`.
    """

    def __init__(self, config: CostmapConfig | None = None,
                 robot_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        self.config = config if config is not None else CostmapConfig()
        cfg = self.config
        self.stats: dict[str, int] = _new_stats()
        self.layer: npt.NDArray[np.uint8] = np.full((cfg.height_cells, cfg.width_cells),
                                                    self.default_value, np.uint8)
        # the class of each lethal cell (255: none), for class-aware inflation
        self.classes: npt.NDArray[np.uint8] = np.full(self.layer.shape, NO_CLASS, np.uint8)
        # which sensors' marks a lethal cell holds (bit 1 << Observation.sensor)
        self.owner: npt.NDArray[np.uint8] = np.zeros(self.layer.shape, np.uint8)
        self.corridor_width: float | None = None   # the last measured free width (m)
        self.robot_xy: tuple[float, float] = (float(robot_xy[0]), float(robot_xy[1]))
        self.robot_yaw = 0.0
        self.origin_cell: tuple[int, int] = self._origin_for(*self.robot_xy)
        self._table: _RayTable | None = None

    # -- geometry ------------------------------------------------------------------------------

    @property
    def default_value(self) -> int:
        """The value of cells nobody has seen: 255 with ``track_unknown``, else 0 (free)."""
        return NO_INFORMATION if self.config.track_unknown else FREE_SPACE

    @property
    def origin_xy(self) -> tuple[float, float]:
        """World position of the corner of cell (0, 0) (the OccupancyGrid origin)."""
        res = self.config.resolution
        return self.origin_cell[0] * res, self.origin_cell[1] * res

    @property
    def centre_cell(self) -> tuple[int, int]:
        """(row, col) of the robot's cell."""
        return self.config.height_cells // 2, self.config.width_cells // 2

    def _lattice(self, v: FloatArray) -> IntArray:
        """World coordinates -> world lattice indices (non-finite -> a far-away index)."""
        q = np.asarray(v, np.float64) / self.config.resolution
        q += _CELL_EPS
        if np.abs(q).max(initial=0.0) < 1e15:   # finite and not absurd: the common case
            return np.floor(q, out=q).astype(np.int64)
        q = np.clip(q, -1e15, 1e15)   # +-inf -> +-1e15
        q[np.isnan(q)] = -1e15
        return np.floor(q).astype(np.int64)

    def _origin_for(self, x: float, y: float) -> tuple[int, int]:
        cx, cy = self._lattice(np.array([x, y]))
        return int(cx) - self.config.width_cells // 2, int(cy) - self.config.height_cells // 2

    def world_to_cell(self, xy: npt.ArrayLike) -> tuple[IntArray, IntArray, BoolArray]:
        """(rows, cols, inside) of world points (N, 2); rows index +y, cols index +x."""
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        g = self._lattice(p)
        cols = g[:, 0] - self.origin_cell[0]
        rows = g[:, 1] - self.origin_cell[1]
        inside = (np.isfinite(p).all(1) & (rows >= 0) & (rows < self.config.height_cells)
                  & (cols >= 0) & (cols < self.config.width_cells))
        return rows, cols, inside

    def update_origin(self, robot_x: float, robot_y: float) -> None:
        """Re-centre the window on the robot, moving the layer by whole cells.

        Cells that stay in the window keep their values (so marks keep their world position);
        newly exposed cells get :attr:`default_value`. A jump that leaves no overlap resets the
        whole layer and counts in ``stats['window_resets']``.
        """
        if not (math.isfinite(robot_x) and math.isfinite(robot_y)):
            raise InputError(f"robot position must be finite, got ({robot_x}, {robot_y})")
        self.robot_xy = (float(robot_x), float(robot_y))
        new = self._origin_for(robot_x, robot_y)
        dx, dy = new[0] - self.origin_cell[0], new[1] - self.origin_cell[1]
        if dx == 0 and dy == 0:
            return
        h, w = self.layer.shape
        self.origin_cell = new
        if abs(dx) >= w or abs(dy) >= h:
            self.stats["window_resets"] += 1
        self.layer = shift_window(self.layer, dx, dy, self.default_value)
        self.classes = shift_window(self.classes, dx, dy, NO_CLASS)
        self.owner = shift_window(self.owner, dx, dy, 0)

    # -- obstacle layer ------------------------------------------------------------------------

    def _finite(self, points: FloatArray, *others: npt.NDArray) -> tuple[npt.NDArray, ...]:
        keep = np.isfinite(points).all(1)
        self.stats["dropped_nonfinite"] += int((~keep).sum())
        return (points[keep], *(o[keep] for o in others))

    @property
    def _reach(self) -> int:
        """The ray table's reach: every end cell in the window (a clipped ray's end may be
        anywhere in it, and its cells are the first steps of the line to that end)."""
        return max(self.layer.shape)

    def _ray_table(self) -> _RayTable | None:
        """The precomputed rays for this window (None when the reach makes them too big)."""
        reach = self._reach
        if _RayTable.size(reach) > _RAY_TABLE_MAX_CELLS:
            return None
        if self._table is None or self._table.reach != reach:
            self._table = _ray_table(reach, self.layer.shape[1] + 2 * reach)
        return self._table

    def _end_cells(self, o: FloatArray, ends: FloatArray
                   ) -> tuple[IntArray, IntArray, BoolArray, BoolArray]:
        """Nav2's ray end cells for rays from ``o`` to finite ``ends`` (N, 2): each end's
        window cell (row, col) after the move onto the window's edge
        (:func:`~.raytrace.clip_to_window`; an end in the window stays in its cell), whether
        that cell lies in the window (Nav2 skips the others), and whether the point itself
        does."""
        rows, cols, inside = self.world_to_cell(ends)
        ok = inside.copy()
        out = ~inside
        if out.any():
            res = self.config.resolution
            h, w = self.layer.shape
            lo = self.origin_xy
            x, y = clip_to_window(o, ends[out, 0], ends[out, 1], lo,
                                  (lo[0] + w * res, lo[1] + h * res))
            rows[out], cols[out], ok[out] = self.world_to_cell(np.stack([x, y], 1))
        return rows, cols, ok, inside

    def clear_rays(self, origin_xy: npt.ArrayLike, end_xy: npt.ArrayLike,
                   hit: npt.ArrayLike, sensor: int = SENSOR_LIDAR) -> None:
        """Free the cells on the rays from the sensor origin to each end point, by Nav2's
        rules (``ObstacleLayer::raytraceFreespace``): the end moved onto the window's edge,
        the ray clipped at ``raytrace_max_range`` in cells along its major axis, every cell
        up to and including the last one freed (a hit's own cell too: marking, which runs
        after all clearing, marks it again when the hit marks). ``hit`` is checked against
        the end points and otherwise unused here. An origin outside the window skips the
        rays (``stats['origins_outside']``), as Nav2.

        Each sensor clears only its own marks, as Nav2's separate obstacle layers for the
        scan and for depth do (``lidar_clears_depth=false``); with ``true`` every ray clears
        both. No ray clears a mark of ``keep_classes`` (:data:`KEPT`). Rays come from a
        table of every ray within the window, built on first use (19 MB and about 0.2 s at
        the defaults, shared by costmaps of one size); a window too big for it rasterises
        each frame's rays.
        """
        o = np.asarray(origin_xy, np.float64).reshape(2)
        ends = np.asarray(end_xy, np.float64).reshape(-1, 2)
        hit_a = np.asarray(hit, bool).reshape(-1)
        if hit_a.shape[0] != ends.shape[0]:
            raise InputError(f"hit has {hit_a.shape[0]} values for {ends.shape[0]} end points")
        ends, hit_a = self._finite(ends, hit_a)
        if ends.shape[0] == 0:
            return
        orow, ocol, oin = self.world_to_cell(o[None])
        if not oin[0]:
            self.stats["origins_outside"] += 1
            return
        orow, ocol = int(orow[0]), int(ocol[0])
        rows, cols, ok, _ = self._end_cells(o, ends)
        h, w = self.layer.shape
        # rays that end in the same cell free the same cells: trace one of each (a depth
        # cloud has many points per cell)
        first = _first_per_key(np.where(ok, rows * w + cols, -1))
        first = first[ok[first]]
        rows, cols = rows[first], cols[first]
        dr, dc = rows - orow, cols - ocol
        # Costmap2D::raytraceLine's clip: the major-axis steps within the cell distance
        steps = clipped_steps(dr, dc, int(max(0.0, math.ceil(
            self.config.raytrace_max_range / self.config.resolution))))
        reach = self._reach
        table = self._ray_table()
        freed = np.zeros((h, w), bool)
        if table is not None:   # each ray's cells: the first steps + 1 of its table row
            ids = (dr + reach) * (2 * reach + 1) + dc + reach
            lens = steps + 1
            idx = np.repeat(table.start[ids] - (np.cumsum(lens) - lens), lens) \
                + np.arange(int(lens.sum()))
            hp, wp = h + 2 * reach, w + 2 * reach
            grid = np.zeros(hp * wp, bool)
            grid[(orow + reach) * wp + ocol + reach + table.flat[idx]] = True
            freed |= grid.reshape(hp, wp)[reach:reach + h, reach:reach + w]
        elif len(rows):   # a window too big for the table: rasterised
            m = len(rows)
            ray, k, _, rr, cc = _ray_cells(np.full(m, orow), np.full(m, ocol), rows, cols)
            sel = k <= steps[ray]
            freed[rr[sel], cc[sel]] = True
        bits = (1 << SENSOR_LIDAR) | (1 << SENSOR_DEPTH) if self.config.lidar_clears_depth \
            else 1 << sensor
        self.owner[freed] &= np.uint8(~bits & 0xFF)
        gone = freed & (self.owner == 0)
        self.layer[gone] = FREE_SPACE
        self.classes[gone] = NO_CLASS
        if sensor == SENSOR_DEPTH:   # a LiDAR mark left where depth's was cleared: no class
            self.classes[freed & (self.owner == 1 << SENSOR_LIDAR)] = NO_CLASS
        self.stats["rays_cleared"] += int(ends.shape[0])

    def mark(self, points_xy: npt.ArrayLike, origin_xy: npt.ArrayLike,
             classes: npt.ArrayLike | None = None, sensor: int = SENSOR_LIDAR) -> None:
        """Set lethal the cells of obstacle points closer than ``obstacle_max_range``.

        The range test is strict (``dist < obstacle_max_range``, as Nav2); points beyond it
        and points outside the window are counted, not marked. With ``classes`` a cell keeps
        the class with the largest inflation radius among the points marking it.
        """
        o = np.asarray(origin_xy, np.float64).reshape(2)
        pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
        cls = None if classes is None else np.asarray(classes, np.uint8).reshape(-1)
        (p, *rest) = self._finite(pts, *(() if cls is None else (cls,)))
        d = p - o
        with np.errstate(over="ignore"):
            near = d[:, 0] ** 2 + d[:, 1] ** 2 < self.config.obstacle_max_range ** 2
        self.stats["points_beyond_range"] += int((~near).sum())
        rows, cols, inside = self.world_to_cell(p[near])
        self.stats["points_outside"] += int((~inside).sum())
        r, c = rows[inside], cols[inside]
        self.layer[r, c] = LETHAL
        self.owner[r, c] |= np.uint8(1 << sensor)
        self.stats["points_marked"] += int(inside.sum())
        if cls is not None:
            k = rest[0][near][inside]
            order = np.argsort(self._class_radius(k), kind="stable")  # largest radius last
            self.classes[r[order], c[order]] = k[order]
            if self.config.keep_classes:   # kept until the window, the footprint or clear()
                kept = np.isin(k, self.config.keep_classes)
                self.owner[r[kept], c[kept]] |= np.uint8(KEPT)

    def _class_radius(self, k: npt.NDArray[np.uint8]) -> FloatArray:
        radii = self.config.class_radii or {}
        lut = np.full(256, -1.0)
        for cid, rad in radii.items():
            lut[int(cid)] = float(rad)
        return lut[k]

    def clear(self) -> None:
        """Forget every mark (Nav2's ClearEntireCostmap, its recovery's first step): every
        cell back to its unseen value, classes and owners with it."""
        self.layer[:] = self.default_value
        self.classes[:] = NO_CLASS
        self.owner[:] = 0

    def footprint_cells(self) -> tuple[IntArray, IntArray]:
        """(rows, cols) Nav2's footprint clearing frees around the robot
        (:func:`~distill.runtime.footprint.footprint_cells`)."""
        return footprint_cells(self.robot_xy, self.robot_yaw, self.config.footprint_radius,
                               self.world_to_cell)

    def clear_footprint(self) -> None:
        """Free the cells under the robot's footprint (:meth:`footprint_cells`), every
        sensor's marks and the kept ones: Nav2's ``footprint_clearing_enabled``."""
        r, c = self.footprint_cells()
        self.layer[r, c] = FREE_SPACE
        self.classes[r, c] = NO_CLASS
        self.owner[r, c] = 0

    def measure_corridor_width(self, steps_per_cell: int = 2) -> float | None:
        """The free width across the robot (m): the distances to the first lethal cell on
        its left and on its right, summed; None when either side is open in the window."""
        res = self.config.resolution
        lat = self.robot_yaw + math.pi / 2
        ux, uy = math.cos(lat), math.sin(lat)
        n = int(min(self.layer.shape) / 2 * steps_per_cell)
        t = (np.arange(1, n + 1) * res / steps_per_cell)
        sides = []
        for sign in (1.0, -1.0):
            xy = np.stack([self.robot_xy[0] + sign * ux * t, self.robot_xy[1] + sign * uy * t], 1)
            rows, cols, inside = self.world_to_cell(xy)
            hit = np.zeros(len(t), bool)
            hit[inside] = self.layer[rows[inside], cols[inside]] == LETHAL
            first = np.flatnonzero(hit)
            if not len(first):
                return None
            sides.append(float(t[first[0]]))
        return sides[0] + sides[1]

    def mean_inflation_radius(self) -> float | None:
        """The inflation radius averaged over the lethal cells (class radii where a cell's
        class has one): the paper's "Infl. (m)" column; None without lethal cells."""
        lethal = self.layer == LETHAL
        if not lethal.any():
            return None
        r = np.full(int(lethal.sum()), max(self.inflation_radius(), self.config.inscribed_radius))
        if self.config.class_radii:
            k = self.classes[lethal]
            cr = self._class_radius(k)
            r = np.where(cr >= 0, np.maximum(cr, self.config.inscribed_radius), r)
        return float(r.mean())

    def inflation_radius(self) -> float:
        """The default inflation radius in use (corridor-width inflation adapts it)."""
        cfg = self.config
        if cfg.corridor_inflation and self.corridor_width is not None:
            return float(min(max(cfg.corridor_fraction * self.corridor_width / 2,
                                 cfg.corridor_min), cfg.corridor_max))
        return cfg.inflation_radius

    def compact(self, origin_xy: npt.ArrayLike, points_xy: npt.ArrayLike,
                classes: npt.ArrayLike | None = None
                ) -> FloatArray | tuple[FloatArray, npt.NDArray[np.uint8]]:
        """Obstacle points (all hits) reduced to those that decide the update.

        Keeps one point per clearing-ray end cell (and class): one that :meth:`mark` marks
        (closer than ``obstacle_max_range``) wherever the cell has one. A ray depends only on
        its origin's cell and its end cell (after the move onto the window's edge), and a
        point in the window marks its own cell, which is that end cell; so the cell is marked
        iff any of its points is, and every point of a cell clears the same ray. The costmap
        after :meth:`update` is the same as with every point, and a depth cloud of tens of
        thousands of points becomes a few hundred. Points whose end falls outside the window
        (Nav2 skips them) are left out. Points are taken relative to this window (call
        :meth:`update_origin` first).
        """
        o = np.asarray(origin_xy, np.float64).reshape(2)
        p = np.asarray(points_xy, np.float64).reshape(-1, 2)
        cls = None if classes is None else np.asarray(classes, np.uint8).reshape(-1)
        fin = np.isfinite(p).all(1)
        if not fin.all():
            p = p[fin]
            cls = None if cls is None else cls[fin]
        if len(p) == 0 or not (np.isfinite(o).all() and np.abs(o).max() < 1e9):
            return p if cls is None else (p, cls)
        rows, cols, ok, inside = self._end_cells(o, p)
        d = p - o
        with np.errstate(over="ignore"):
            near = d[:, 0] ** 2 + d[:, 1] ** 2 < self.config.obstacle_max_range ** 2
        marks = near & inside   # in range and in the window: marks its own cell
        key = rows * self.layer.shape[1] + cols
        if cls is not None:
            key = (key << 8) | cls
        keep = _first_per_key(np.where(ok, (key << 1) | ~marks, -1))  # a marking point first
        keep = keep[ok[keep]]
        return p[keep] if cls is None else (p[keep], cls[keep])

    def update(self, robot_xy: npt.ArrayLike, observations: list[Observation],
               robot_yaw: float = 0.0) -> None:
        """One costmap cycle: re-centre, clear all rays, mark all points, free the footprint
        (and, with corridor-width inflation, measure the free width across the robot).

        Clearing runs for every observation before any marking, so one sensor's free rays
        never erase another's obstacle from the same cycle.
        """
        x, y = (float(v) for v in np.asarray(robot_xy, np.float64).reshape(2))
        self.update_origin(x, y)
        self.robot_yaw = float(robot_yaw)
        self.stats["updates"] += 1
        clean = [(ob, *self._finite(ob.points_xy, ob.hit,
                                    *(() if ob.classes is None else (ob.classes,))))
                 for ob in observations]
        for ob, pts, hit, *_ in clean:
            if ob.clear:
                self.clear_rays(ob.origin_xy, pts, hit, ob.sensor)
        for ob, pts, hit, *cls in clean:
            if ob.mark:
                self.mark(pts[hit], ob.origin_xy, cls[0][hit] if cls else None, ob.sensor)
        self.clear_footprint()
        if self.config.corridor_inflation:   # the last measured width holds while one
            width = self.measure_corridor_width()   # side is open (a glass wall, a door)
            if width is not None:
                self.corridor_width = width
                self.stats["corridor_measured"] += 1

    def scan_observation(self, ranges: npt.ArrayLike, angle_min: float, angle_increment: float,
                         range_min: float, range_max: float,
                         sensor_pose_xyyaw: tuple[float, float, float]) -> Observation:
        """A sensor_msgs/LaserScan as a world-frame :class:`Observation` (REP-117), as Nav2's
        obstacle layer takes it with ``inf_is_valid: true``: +inf (no return) becomes
        ``range_max - 1e-4`` (``laserScanValidInfCallback``, in float32), then laser_geometry
        keeps the ranges in ``[range_min, range_max)``. Every kept beam clears its ray and
        marks where it is closer than ``obstacle_max_range`` (a no-return beam too, on a
        LiDAR whose range_max is that short, as in Nav2). NaN and -inf are ignored and
        counted in ``stats['dropped_nonfinite']``; finite ranges outside ``[range_min,
        range_max)`` in ``stats['beams_out_of_range']``.
        """
        r = np.asarray(ranges, np.float32).reshape(-1)
        sx, sy, yaw = (float(v) for v in sensor_pose_xyyaw)
        angles = yaw + angle_min + angle_increment * np.arange(r.size)
        finite = np.isfinite(r)
        bad = np.isnan(r) | np.isneginf(r)
        r = np.where(np.isposinf(r), np.float32(range_max) - np.float32(1e-4), r)
        r64 = r.astype(np.float64)
        use = (r64 < float(np.float32(range_max))) & (r64 >= float(np.float32(range_min)))
        self.stats["dropped_nonfinite"] += int(bad.sum())
        self.stats["beams_out_of_range"] += int((finite & ~use).sum())
        dist, a = r64[use], angles[use]
        pts = np.stack([sx + dist * np.cos(a), sy + dist * np.sin(a)], axis=1)
        return Observation(np.array([sx, sy]), pts, np.ones(len(pts), bool))

    # -- output --------------------------------------------------------------------------------

    def costs(self, inflate: bool = True) -> npt.NDArray[np.uint8]:
        """The master grid: the layer combined with inflation by max (see the module notes).

        An unknown cell takes the inflation cost where that is > 0, else stays 255.
        """
        if not inflate:
            return self.layer.copy()
        cfg = self.config
        lethal = self.layer == LETHAL
        radius = max(self.inflation_radius(), cfg.inscribed_radius)
        if not cfg.class_radii:
            infl = inflation_costs(lethal, cfg.resolution, cfg.inscribed_radius, radius,
                                   cfg.cost_scaling_factor)
        else:   # each class with its own radius; cells without a listed class: the default
            listed = np.isin(self.classes, list(cfg.class_radii))
            infl = inflation_costs(lethal & ~listed, cfg.resolution, cfg.inscribed_radius,
                                   radius, cfg.cost_scaling_factor)
            for cid, rad in cfg.class_radii.items():
                mask = lethal & (self.classes == int(cid))
                if mask.any():
                    infl = np.maximum(infl, inflation_costs(
                        mask, cfg.resolution, cfg.inscribed_radius,
                        max(float(rad), cfg.inscribed_radius), cfg.cost_scaling_factor))
        merged = np.maximum(self.layer, infl)
        unknown = self.layer == NO_INFORMATION
        if not unknown.any():   # always so without track_unknown
            return merged
        return np.where(unknown & (infl > 0), infl, merged).astype(np.uint8)

    def occupancy_grid(self, inflate: bool = True) -> dict:
        """Fields of a nav_msgs/OccupancyGrid: ``data`` (int8, row-major from cell (0, 0)) and
        ``info`` (resolution, width, height, origin_x, origin_y of cell (0, 0)'s corner)."""
        ox, oy = self.origin_xy
        cfg = self.config
        return {"data": to_occupancy_grid(self.costs(inflate)).reshape(-1),
                "info": {"resolution": cfg.resolution, "width": cfg.width_cells,
                         "height": cfg.height_cells, "origin_x": ox, "origin_y": oy}}
