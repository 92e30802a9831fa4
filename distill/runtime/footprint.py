"""The robot's footprint as Nav2 clears it: ``makeFootprintFromRadius``'s 16-point polygon,
rotated by the robot's yaw, filled by ``Costmap2D::convexFillCells``.

Apart from :mod:`distill.runtime.costmap` so that each reads in one sitting. Imports numpy
only (onboard runtime).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from distill.runtime.raytrace import _ray_cells

IntArray = npt.NDArray[np.int64]
FOOTPRINT_POINTS = 16   # Nav2's makeFootprintFromRadius: a 16-point polygon


def footprint_cells(robot_xy: tuple[float, float], yaw: float, radius: float,
                    world_to_cell: Callable) -> tuple[IntArray, IntArray]:
    """(rows, cols) Nav2's footprint clearing frees for a robot of ``radius`` at ``robot_xy``
    and ``yaw``: the circle as ``makeFootprintFromRadius`` gives it (16 points, rotated by
    the yaw), filled by ``Costmap2D::convexFillCells`` (the outline's Bresenham lines, then
    per column the span its walk takes). ``world_to_cell`` is the costmap's. Empty when a
    corner is outside the window, as Nav2's ``setConvexPolygonCost`` then fills nothing."""
    a = np.arange(FOOTPRINT_POINTS) * 2 * math.pi / FOOTPRINT_POINTS
    fx, fy = np.cos(a) * radius, np.sin(a) * radius
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = robot_xy
    rows, cols, inside = world_to_cell(np.stack([x + fx * c - fy * s, y + fx * s + fy * c], 1))
    empty = np.zeros(0, np.int64)
    if not inside.all():
        return empty, empty
    nxt = np.roll(np.arange(FOOTPRINT_POINTS), -1)
    _, _, _, rr, cc = _ray_cells(rows, cols, rows[nxt], cols[nxt])
    order = np.argsort(cc, kind="stable")   # its bubble sort by x is stable
    px, py = cc[order].tolist(), rr[order].tolist()
    fill_r, fill_c, i = [], [], 0
    for col in range(px[0], px[-1] + 1):
        if i >= len(px) - 1:
            break
        lo, hi = (py[i], py[i + 1]) if py[i] < py[i + 1] else (py[i + 1], py[i])
        i += 2
        while i < len(px) and px[i] == col:
            if py[i] < lo:
                lo = py[i]
            elif py[i] > hi:
                hi = py[i]
            i += 1
        fill_r += range(lo, hi + 1)
        fill_c += [col] * (hi - lo + 1)
    return (np.concatenate([rr, np.asarray(fill_r, np.int64)]),
            np.concatenate([cc, np.asarray(fill_c, np.int64)]))
