"""Nav2's obstacle layer transcribed rule for rule, to check that the clouds the node
publishes rebuild our costmap (tests/test_nav2_clouds.py). Not product code: a reference,
written from nav2_costmap_2d's sources, deliberately cell by cell and slow.

Transcribed:
* ``ObservationBuffer::bufferCloud``: the sensor origin is the cloud frame's origin in the
  global frame; points outside [min_obstacle_height, max_obstacle_height] are dropped.
* laser_geometry's projection of a ``LaserScan`` (ranges in [range_min, range_max)), and
  ``ObstacleLayer::laserScanValidInfCallback`` (+inf -> range_max - 1e-4).
* ``ObstacleLayer::updateBounds``: every clearing observation's ``raytraceFreespace`` first
  (the end point moved onto the map's edge, ``Costmap2D::raytraceLine`` with the cell
  distance of ``raytrace_max_range``, ``bresenham2D`` including its last cell), then every
  marking point (height band, 3D squared distance from the origin, strict
  ``< obstacle_max_range``, ``worldToMap``).
* ``ObstacleLayer::updateCosts``' footprint clearing: ``setConvexPolygonCost`` of the
  footprint (``makeFootprintFromRadius``: 16 points) through ``convexFillCells``.
* ``updateWithMax`` to combine layers.

One placement is ours: the window follows the grid it is compared with (the same cells),
where Nav2's rolling window is ``robot - size / 2`` truncated to whole cells.
"""

from __future__ import annotations

import math

import numpy as np

FREE, LETHAL, UNKNOWN = 0, 254, 255


def _sign(x: int) -> int:
    return 1 if x > 0 else -1     # nav2's sign(): -1 for 0


def bresenham2d(abs_da: int, abs_db: int, error_b: int, offset_a: int, offset_b: int,
                offset: int, max_length: int) -> list[int]:
    out = []
    end = min(max_length, abs_da)
    for _ in range(end):
        out.append(offset)
        offset += offset_a
        error_b += abs_db
        if error_b >= abs_da:
            offset += offset_b
            error_b -= abs_da
    out.append(offset)
    return out


def raytrace_line(size_x: int, x0: int, y0: int, x1: int, y1: int,
                  max_length: int = 2 ** 32 - 1, min_length: int = 0) -> list[int]:
    dx_full, dy_full = x1 - x0, y1 - y0
    dist = math.hypot(dx_full, dy_full)
    if dist < min_length:
        return []
    if dist > 0.0:
        min_x0 = int(x0 + dx_full / dist * min_length)
        min_y0 = int(y0 + dy_full / dist * min_length)
    else:
        min_x0, min_y0 = x0, y0
    offset = min_y0 * size_x + min_x0
    dx, dy = x1 - min_x0, y1 - min_y0
    abs_dx, abs_dy = abs(dx), abs(dy)
    offset_dx, offset_dy = _sign(dx), _sign(dy) * size_x
    scale = 1.0 if dist == 0.0 else min(1.0, max_length / dist)
    if abs_dx >= abs_dy:
        return bresenham2d(abs_dx, abs_dy, abs_dx // 2, offset_dx, offset_dy, offset,
                           int(scale * abs_dx))
    return bresenham2d(abs_dy, abs_dx, abs_dy // 2, offset_dy, offset_dx, offset,
                       int(scale * abs_dy))


def footprint_from_radius(radius: float) -> list[tuple[float, float]]:
    n = 16
    return [(math.cos(i * 2 * math.pi / n) * radius, math.sin(i * 2 * math.pi / n) * radius)
            for i in range(n)]


def scan_to_cloud(ranges: np.ndarray, angle_min: float, angle_increment: float,
                  range_min: float, range_max: float, inf_is_valid: bool) -> np.ndarray:
    """(N, 3) points in the laser frame, as laser_geometry projects them."""
    r = np.asarray(ranges, np.float32)
    if inf_is_valid:   # float message.range_max - float epsilon
        r = np.where(np.isposinf(r), np.float32(range_max) - np.float32(1e-4), r)
    r = r.astype(np.float64)
    a = angle_min + angle_increment * np.arange(len(r))
    keep = (r < range_max) & (r >= range_min)
    return np.stack([r[keep] * np.cos(a[keep]), r[keep] * np.sin(a[keep]),
                     np.zeros(int(keep.sum()))], 1)


class ObstacleLayer:
    """One ``nav2_costmap_2d::ObstacleLayer`` (rolling, world-aligned).

    ``sources``: name -> dict of the observation source's parameters (``marking``,
    ``clearing``, ``obstacle_max_range``, ``obstacle_min_range``, ``raytrace_max_range``,
    ``raytrace_min_range``, ``min_obstacle_height``, ``max_obstacle_height``)."""

    def __init__(self, size_x: int, size_y: int, resolution: float, params: dict,
                 robot_radius: float, track_unknown: bool = False):
        self.size_x, self.size_y, self.res = size_x, size_y, resolution
        self.default = UNKNOWN if track_unknown else FREE
        self.grid = np.full(size_x * size_y, self.default, np.uint8)
        self.origin_cell: tuple[int, int] | None = None
        self.min_h = float(params.get("min_obstacle_height", 0.0))
        self.max_h = float(params.get("max_obstacle_height", 2.0))
        self.footprint_clearing = bool(params.get("footprint_clearing_enabled", True))
        self.sources = {n: params[n] for n in params["observation_sources"].split()}
        self.footprint = footprint_from_radius(robot_radius)

    @property
    def origin(self) -> tuple[float, float]:
        return self.origin_cell[0] * self.res, self.origin_cell[1] * self.res

    def place(self, origin_cell: tuple[int, int]) -> None:
        """Move the window to lattice cell ``origin_cell``; cells that stay keep their value
        (``Costmap2D::updateOrigin``), new ones get the default."""
        if self.origin_cell is not None and origin_cell != self.origin_cell:
            dx = origin_cell[0] - self.origin_cell[0]
            dy = origin_cell[1] - self.origin_cell[1]
            old = self.grid.reshape(self.size_y, self.size_x)
            new = np.full_like(old, self.default)
            if abs(dx) < self.size_x and abs(dy) < self.size_y:
                new[max(0, -dy):self.size_y - max(0, dy), max(0, -dx):self.size_x - max(0, dx)] = \
                    old[max(0, dy):self.size_y - max(0, -dy), max(0, dx):self.size_x - max(0, -dx)]
            self.grid = new.reshape(-1)
        self.origin_cell = origin_cell

    def world_to_map(self, wx: float, wy: float) -> tuple[int, int] | None:
        ox, oy = self.origin
        if wx < ox or wy < oy:
            return None
        mx, my = int((wx - ox) / self.res), int((wy - oy) / self.res)
        if mx < self.size_x and my < self.size_y:
            return mx, my
        return None

    def cell_distance(self, d: float) -> int:
        return int(max(0.0, math.ceil(d / self.res)))

    @staticmethod
    def buffer(src: dict, origin: np.ndarray, points: np.ndarray) -> tuple:
        """``ObservationBuffer::bufferCloud``: the points within the source's height band."""
        z = points[:, 2]
        keep = (z <= float(src.get("max_obstacle_height", 0.0))) & \
            (z >= float(src.get("min_obstacle_height", 0.0)))
        return origin, points[keep]

    def raytrace_freespace(self, src: dict, origin: np.ndarray, cloud: np.ndarray) -> None:
        ox, oy = float(origin[0]), float(origin[1])
        start = self.world_to_map(ox, oy)
        if start is None:
            return
        x0, y0 = start
        origin_x, origin_y = self.origin
        map_end_x = origin_x + self.size_x * self.res
        map_end_y = origin_y + self.size_y * self.res
        max_cells = self.cell_distance(float(src.get("raytrace_max_range", 3.0)))
        min_cells = self.cell_distance(float(src.get("raytrace_min_range", 0.0)))
        for wx, wy in cloud[:, :2].astype(np.float64):
            a, b = wx - ox, wy - oy
            if wx < origin_x:
                t = (origin_x - ox) / a
                wx, wy = origin_x, oy + b * t
            if wy < origin_y:
                t = (origin_y - oy) / b
                wx, wy = ox + a * t, origin_y
            if wx > map_end_x:
                t = (map_end_x - ox) / a
                wx, wy = map_end_x - .001, oy + b * t
            if wy > map_end_y:
                t = (map_end_y - oy) / b
                wx, wy = ox + a * t, map_end_y - .001
            end = self.world_to_map(wx, wy)
            if end is None:
                continue
            for idx in raytrace_line(self.size_x, x0, y0, end[0], end[1], max_cells,
                                     min_cells):
                self.grid[idx] = FREE

    def mark(self, src: dict, origin: np.ndarray, cloud: np.ndarray) -> None:
        sq_max = float(src.get("obstacle_max_range", 2.5)) ** 2
        sq_min = float(src.get("obstacle_min_range", 0.0)) ** 2
        for px, py, pz in cloud.astype(np.float64):
            if pz < self.min_h or pz > self.max_h:
                continue
            sq = (px - origin[0]) ** 2 + (py - origin[1]) ** 2 + (pz - origin[2]) ** 2
            if sq >= sq_max or sq < sq_min:
                continue
            cell = self.world_to_map(px, py)
            if cell is None:
                continue
            self.grid[cell[1] * self.size_x + cell[0]] = LETHAL

    def update(self, robot: tuple[float, float, float], observations: dict) -> None:
        """One cycle: ``observations`` maps a source name to (origin xyz, points (N, 3)), both
        in the global frame, or to nothing this cycle (the buffer keeps only the latest, as
        with ``observation_persistence: 0``, and an absent one is skipped)."""
        obs = {n: self.buffer(self.sources[n], *o) for n, o in observations.items()
               if n in self.sources and o is not None}
        for n, (origin, cloud) in obs.items():
            if self.sources[n].get("clearing", False):
                self.raytrace_freespace(self.sources[n], origin, cloud)
        for n, (origin, cloud) in obs.items():
            if self.sources[n].get("marking", True):
                self.mark(self.sources[n], origin, cloud)
        if self.footprint_clearing:
            self.clear_footprint(robot)

    def clear_footprint(self, robot: tuple[float, float, float]) -> None:
        x, y, yaw = robot
        c, s = math.cos(yaw), math.sin(yaw)
        poly = []
        for fx, fy in self.footprint:
            cell = self.world_to_map(x + fx * c - fy * s, y + fx * s + fy * c)
            if cell is None:
                return          # "Polygon lies outside map bounds, so we can't fill it"
            poly.append(cell)
        outline = []
        for i in range(len(poly)):
            (ax, ay), (bx, by) = poly[i], poly[(i + 1) % len(poly)]
            outline += raytrace_line(self.size_x, ax, ay, bx, by)
        # convexFillCells: the outline sorted by x (its bubble sort is stable), then per
        # column the span from its least to its greatest y, taken as the loop takes it
        cells = sorted(((i % self.size_x, i // self.size_x) for i in outline),
                       key=lambda p: p[0])
        fill, i = [], 0
        for x in range(cells[0][0], cells[-1][0] + 1):
            if i >= len(cells) - 1:
                break
            lo, hi = (cells[i], cells[i + 1]) if cells[i][1] < cells[i + 1][1] else \
                (cells[i + 1], cells[i])
            i += 2
            while i < len(cells) and cells[i][0] == x:
                if cells[i][1] < lo[1]:
                    lo = cells[i]
                elif cells[i][1] > hi[1]:
                    hi = cells[i]
                i += 1
            fill += [(x, y) for y in range(lo[1], hi[1] + 1)]
        for cx, cy in cells + fill:
            self.grid[cy * self.size_x + cx] = FREE

    def layer(self) -> np.ndarray:
        return self.grid.reshape(self.size_y, self.size_x)


def combine_max(layers: list[np.ndarray]) -> np.ndarray:
    """``updateWithMax`` over the layers onto a master that starts unknown (0 here: Nav2
    resets the master to the default value each cycle)."""
    master = np.zeros_like(layers[0])
    for g in layers:
        take = (g != UNKNOWN) & ((master == UNKNOWN) | (master < g))
        master = np.where(take, g, master)
    return master
