"""A global plan on the local costmap, as Nav2's planner server gives its controller one.

MPPI alone follows the scene's path (the corridor's centre line) with a 2 s horizon: a
passage that opens 0.4 m off the line behind an obstacle longer than the horizon is out of
its reach. Nav2 replans a path on the costmap about once a second (its default behaviour
tree) and the controller follows that path. This module does the same on the runtime's
rolling window:

* cell costs as NavFn sets them (``nav2_navfn_planner/navfn.hpp``): ``neutral_cost +
  cost_factor * c`` for a free or inflated cell (``c`` < 253), no passage through an
  inscribed or lethal cell (>= 253); an unknown cell (255, ``track_unknown``) costs 253
  where ``allow_unknown``, as NavFn's, and blocks otherwise;
* the plan's target is the farthest point of the scene's path (from the robot's projection
  on, towards the goal) inside the window, ``margin`` in from its edge, or the goal itself;
* Dijkstra from the robot's cell (8-connected, a step's cost the entered cell's times its
  length). The plan ends at the target's cell where it is reachable, else at the cheapest
  of the reachable cells nearest to it (where the costmap blocks the way);
* the returned path is that plan, points ``spacing`` apart, followed by the rest of the
  scene's path to the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from distill.core.errors import InputError
from distill.runtime.costmap import INSCRIBED, NO_INFORMATION

PLANNERS = ("navfn", "none")


@dataclass
class PlannerConfig:
    kind: str = "navfn"          # navfn: replan on the costmap; none: the scene's path only
    period_s: float = 1.0        # replanning period (Nav2's default tree: 1 Hz)
    neutral_cost: float = 50.0   # NavFn's COST_NEUTRAL
    cost_factor: float = 0.8     # NavFn's COST_FACTOR
    allow_unknown: bool = True   # plan through unknown cells (NavFn's default)
    margin: float = 0.3          # m: the target stays this far inside the window
    spacing: float = 0.2         # m between the plan's points

    def __post_init__(self) -> None:
        if self.kind not in PLANNERS:
            raise InputError(f"planner.kind must be one of {PLANNERS}, got {self.kind!r}")
        for k in ("period_s", "neutral_cost", "spacing"):
            if not getattr(self, k) > 0:
                raise InputError(f"planner.{k} must be > 0, got {getattr(self, k)}")
        if not self.cost_factor >= 0 or not self.margin >= 0:
            raise InputError(f"planner.cost_factor and planner.margin must be >= 0, got "
                             f"{self.cost_factor}, {self.margin}")


def _dense(path: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along the polyline ``path`` about ``step`` apart, and the index of the
    polyline vertex each point's segment ends at."""
    pts, ends = [path[0]], [1]
    for i in range(len(path) - 1):
        a, b = path[i], path[i + 1]
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        t = np.arange(1, n + 1)[:, None] / n
        pts.extend(a + t * (b - a))
        ends.extend([i + 1] * n)
    return np.asarray(pts), np.asarray(ends)


def _cell_costs(costs: np.ndarray, cfg: PlannerConfig) -> np.ndarray:
    """NavFn's traversal cost per cell; inf where the plan may not pass."""
    c = np.asarray(costs, np.float64)
    out = cfg.neutral_cost + cfg.cost_factor * c
    out[c >= INSCRIBED] = np.inf
    if cfg.allow_unknown:
        out[c == NO_INFORMATION] = float(INSCRIBED)
    return out


def _graph(cell: np.ndarray) -> csr_matrix:
    """The 8-connected grid: an edge into every passable cell, its cost times the step."""
    h, w = cell.shape
    idx = np.arange(h * w).reshape(h, w)
    src, dst, wt = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == dc == 0:
                continue
            rs, re = max(0, -dr), h - max(0, dr)
            cs, ce = max(0, -dc), w - max(0, dc)
            into = cell[rs + dr:re + dr, cs + dc:ce + dc]
            ok = np.isfinite(into)
            src.append(idx[rs:re, cs:ce][ok])
            dst.append(idx[rs + dr:re + dr, cs + dc:ce + dc][ok])
            wt.append(into[ok] * np.hypot(dr, dc))
    return csr_matrix((np.concatenate(wt), (np.concatenate(src), np.concatenate(dst))),
                      shape=(h * w, h * w))


def plan(costs: np.ndarray, origin_xy: tuple[float, float], resolution: float,
         start_xy: np.ndarray, path: np.ndarray, cfg: PlannerConfig) -> np.ndarray | None:
    """The path (N, 2) for the controller from ``start_xy`` over the costmap ``costs`` (Nav2
    costs, rows +y, cell (0, 0) at ``origin_xy``) towards the end of the scene's ``path``;
    None where no cell can be reached from the start (the controller keeps its path)."""
    costs = np.asarray(costs)
    h, w = costs.shape
    res = float(resolution)
    ox, oy = float(origin_xy[0]), float(origin_xy[1])
    start = np.asarray(start_xy, np.float64)[:2]
    path = np.asarray(path, np.float64).reshape(-1, 2)
    pts, ends = _dense(path, 0.5 * res)
    # the target: the farthest point from the robot's projection on that stays inside
    lo = np.array([ox, oy]) + cfg.margin
    hi = np.array([ox + w * res, oy + h * res]) - cfg.margin
    i0 = int(np.argmin(np.linalg.norm(pts - start, axis=1)))
    inside = np.all((pts[i0:] >= lo) & (pts[i0:] <= hi), axis=1)
    if not inside[0]:
        return None
    i_t = i0 + (len(inside) - 1 if inside.all() else int(np.argmin(inside)) - 1)
    target = pts[i_t]
    col0, row0 = int((start[0] - ox) // res), int((start[1] - oy) // res)
    if not (0 <= row0 < h and 0 <= col0 < w):
        return None
    cell = _cell_costs(costs, cfg)
    cell[row0, col0] = cfg.neutral_cost        # the robot may leave its own cell
    dist, pred = dijkstra(_graph(cell), indices=row0 * w + col0, return_predecessors=True)
    reach = np.isfinite(dist)
    if reach.sum() <= 1:
        return None
    rows, cols = np.divmod(np.arange(h * w), w)
    cx, cy = ox + (cols + 0.5) * res, oy + (rows + 0.5) * res
    to_target = np.hypot(cx - target[0], cy - target[1]) / res
    near = reach & (to_target <= to_target[reach].min() + 0.5)
    end = int(np.argmin(np.where(near, dist, np.inf)))
    cells = [end]
    while cells[-1] != row0 * w + col0:
        cells.append(int(pred[cells[-1]]))
    cells.reverse()
    xy = np.stack([cx[cells], cy[cells]], axis=1)
    keep = max(1, int(round(cfg.spacing / res)))
    xy = np.vstack([start, xy[keep::keep], xy[-1:]])
    return np.vstack([xy, target[None], path[ends[i_t]:]])
