"""Ground-truth occupancy on any grid: the static map of a sequence plus its moving objects.

The synthetic world writes ``map.yaml``/``map.pgm`` (static geometry within the height band)
and ``dynamic.csv`` (every moving cylinder per frame). :func:`true_grid` rasterises both onto
an arbitrary world-aligned grid (for example a rolling local costmap window), so costmaps can
be scored against truth for any frame. Rasterisation is conservative: a cell is occupied when
an obstacle overlaps any part of it, so thin glass panes are never lost between cell centres.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from distill.core.errors import InputError
from distill.data.occupancy_map import OCCUPIED, OccupancyMap

DYNAMIC_HEADER = ["index", "object", "class", "cx", "cy", "radius", "z0", "z1"]


@dataclass
class Grid:
    """A world-aligned grid: ``origin`` is the corner of cell (0, 0), rows along +y."""

    origin: tuple[float, float]
    shape: tuple[int, int]  # rows, cols
    resolution: float

    def cell_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        r = self.resolution
        x0 = self.origin[0] + np.arange(self.shape[1]) * r
        y0 = self.origin[1] + np.arange(self.shape[0]) * r
        return x0, x0 + r, y0, y0 + r


def rasterise_boxes(grid: Grid, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Cells overlapped by axis-aligned rectangles (N, 2) lo/hi in x, y."""
    out = np.zeros(grid.shape, bool)
    x0, x1, y0, y1 = grid.cell_bounds()
    for (ax, ay), (bx, by) in zip(lo, hi, strict=True):
        cols = np.flatnonzero((x1 > ax) & (x0 < bx))
        rows = np.flatnonzero((y1 > ay) & (y0 < by))
        if cols.size and rows.size:
            out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] = True
    return out


def rasterise_circles(grid: Grid, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Cells whose square overlaps a disc."""
    out = np.zeros(grid.shape, bool)
    x0, x1, y0, y1 = grid.cell_bounds()
    for (cx, cy), rad in zip(centres, radii, strict=True):
        cols = np.flatnonzero((x1 > cx - rad) & (x0 < cx + rad))
        rows = np.flatnonzero((y1 > cy - rad) & (y0 < cy + rad))
        if not (cols.size and rows.size):
            continue
        dx = np.maximum(np.maximum(x0[cols] - cx, cx - x1[cols]), 0)
        dy = np.maximum(np.maximum(y0[rows] - cy, cy - y1[rows]), 0)
        hit = (dy[:, None] ** 2 + dx[None, :] ** 2) <= rad * rad
        out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1] |= hit
    return out


def in_band(z0: np.ndarray, z1: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    return (np.asarray(z1) >= band[0]) & (np.asarray(z0) <= band[1])


def read_dynamic(path: str | Path) -> dict[int, np.ndarray]:
    """``dynamic.csv`` -> {frame index: (K, 7) array of object, class, cx, cy, r, z0, z1}."""
    path = Path(path)
    rows: dict[int, list[list[float]]] = defaultdict(list)
    if not path.is_file():
        return {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames != DYNAMIC_HEADER:
            raise InputError(f"{path}: header must be {DYNAMIC_HEADER}, got {reader.fieldnames}")
        for lineno, row in enumerate(reader, start=2):
            try:
                rows[int(row["index"])].append([float(row[k]) for k in DYNAMIC_HEADER[1:]])
            except (TypeError, ValueError) as e:
                raise InputError(f"{path}:{lineno}: bad row {row} ({e})") from e
    return {k: np.array(v, np.float64) for k, v in rows.items()}


def _overlap_range(lo: np.ndarray, hi: np.ndarray, origin: float, res: float, n: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Index range [first, last] of map cells overlapping each interval [lo, hi)."""
    first = np.floor((lo - origin) / res + 1e-9).astype(np.int64)
    last = np.ceil((hi - origin) / res - 1e-9).astype(np.int64) - 1
    return np.clip(first, 0, n), np.clip(last, -1, n - 1)


def true_grid(static: OccupancyMap, dynamic: np.ndarray | None, grid: Grid,
              band: tuple[float, float] = (0.05, 2.0)) -> np.ndarray:
    """Occupied cells of ``grid``: any overlapped static map cell, or a moving object in band.

    The static map is resampled exactly: a grid cell is occupied when any occupied map cell
    overlaps it (a 2-D prefix sum counts them), whatever the two grids' resolutions and
    offsets. The map's origin yaw must be 0 (world-aligned), as the synthetic world writes.
    """
    if abs(static.origin[2]) > 1e-9:
        raise InputError("true_grid: the static map must be world-aligned (origin yaw 0)")
    x0, x1, y0, y1 = grid.cell_bounds()
    rows, cols = static.shape
    c_first, c_last = _overlap_range(x0, x1, static.origin[0], static.resolution, cols)
    r_first, r_last = _overlap_range(y0, y1, static.origin[1], static.resolution, rows)
    occ = (static.grid == OCCUPIED).astype(np.int32)
    S = np.zeros((rows + 1, cols + 1), np.int64)
    S[1:, 1:] = occ.cumsum(0).cumsum(1)
    rf, rl = r_first[:, None], r_last[:, None] + 1
    cf, cl = c_first[None, :], c_last[None, :] + 1
    rl, cl = np.maximum(rl, rf), np.maximum(cl, cf)  # empty ranges count nothing
    count = S[rl, cl] - S[rf, cl] - S[rl, cf] + S[rf, cf]
    out = count > 0
    if dynamic is not None and len(dynamic):
        keep = in_band(dynamic[:, 5], dynamic[:, 6], band)
        d = dynamic[keep]
        out |= rasterise_circles(grid, d[:, 2:4], d[:, 4])
    return out
