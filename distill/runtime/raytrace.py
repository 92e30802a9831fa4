"""Ray traversal for the costmap's clearing rays: Nav2's Bresenham, one ray or many at once.

:func:`bresenham` is Nav2's ``bresenham2D`` as a per-ray loop, the reference (the axis with
the larger |delta| steps every cell, columns on a tie; the error term starts at
``|d_major| // 2``). :func:`bresenham_rays` (and :func:`_ray_cells` under it) is the closed
form of that error term, vectorised over many rays, with the same cells. :class:`_RayTable`
holds every ray within a reach once, so that ``RollingCostmap.clear_rays`` slices rays out
of it instead of rasterising each frame's; :func:`_first_per_key` keeps one of each group
(one ray per end cell in ``clear_rays``, one point per ray end in ``compact``).

Apart from :mod:`distill.runtime.costmap` so that each reads in one sitting; the costmap
imports this module (and re-exports its names), so it imports nothing from the costmap.
Imports numpy only (onboard runtime).
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

from distill.core.errors import InputError

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


# ---------------------------------------------------------------------------------------------
# Ray traversal


def bresenham(r0: int, c0: int, r1: int, c1: int) -> IntArray:
    """Cells (K, 2) as (row, col) from (r0, c0) to (r1, c1), both ends included, in order.

    Nav2's ``bresenham2D``: the axis with the larger |delta| (columns on a tie) steps every
    cell; the error term starts at ``|d_major| // 2`` and the minor axis steps when it reaches
    ``|d_major|``. A per-ray loop: the reference for :func:`bresenham_rays`.
    """
    r0, c0, r1, c1 = int(r0), int(c0), int(r1), int(c1)
    dr, dc = r1 - r0, c1 - c0
    sr, sc = (dr > 0) - (dr < 0), (dc > 0) - (dc < 0)
    ar, ac = abs(dr), abs(dc)
    cells = []
    r, c = r0, c0
    if ac >= ar:
        err = ac // 2
        for _ in range(ac):
            cells.append((r, c))
            c += sc
            err += ar
            if err >= ac:
                r += sr
                err -= ac
    else:
        err = ar // 2
        for _ in range(ar):
            cells.append((r, c))
            r += sr
            err += ac
            if err >= ar:
                c += sc
                err -= ar
    cells.append((r, c))
    return np.asarray(cells, np.int64).reshape(-1, 2)


def _ray_cells(r0: IntArray, c0: IntArray, r1: IntArray,
               c1: IntArray) -> tuple[IntArray, IntArray, IntArray, IntArray, IntArray]:
    """Vectorised Bresenham: (ray index, step k, steps n of that ray, rows, cols)."""
    dr, dc = r1 - r0, c1 - c0
    ar, ac = np.abs(dr), np.abs(dc)
    col_major = ac >= ar
    n = np.maximum(ar, ac)
    minor_d = np.where(col_major, ar, ac)
    counts = n + 1
    ray = np.repeat(np.arange(r0.size), counts)
    starts = np.cumsum(counts) - counts
    k = np.arange(int(counts.sum()), dtype=np.int64) - starts[ray]
    nr = n[ray]
    # after k major steps the error term has accumulated n//2 + k*|d_minor|: one minor step
    # per n of it (closed form of the loop in `bresenham`)
    minor = (nr // 2 + k * minor_d[ray]) // np.maximum(nr, 1)
    cm = col_major[ray]
    rows = r0[ray] + np.sign(dr)[ray] * np.where(cm, minor, k)
    cols = c0[ray] + np.sign(dc)[ray] * np.where(cm, k, minor)
    return ray, k, nr, rows, cols


def bresenham_rays(r0: npt.ArrayLike, c0: npt.ArrayLike, r1: npt.ArrayLike,
                   c1: npt.ArrayLike) -> tuple[IntArray, IntArray, IntArray]:
    """:func:`bresenham` for many rays at once: (ray index, rows, cols), rays in order.

    The cells of ray i, in order, are ``rows[ray == i], cols[ray == i]``; identical to the
    loop version (closed form of its error term).
    """
    a = [np.atleast_1d(np.asarray(v, np.int64)) for v in (r0, c0, r1, c1)]
    if len({v.shape for v in a}) != 1 or a[0].ndim != 1:
        raise InputError("r0, c0, r1, c1 must be 1-D and of one length")
    ray, _, _, rows, cols = _ray_cells(*a)
    return ray, rows, cols


def _first_per_key(key: IntArray) -> IntArray:
    """Indices of one element per distinct non-negative key: the first in (key, index) order.

    One plain sort of the key packed with the index (numpy's vectorised integer sort) instead
    of a stable argsort; keys too wide to pack fall back to the stable argsort.
    """
    n = key.size
    if n == 0:
        return np.zeros(0, np.int64)
    bits = max(1, int(n - 1).bit_length())
    if int(key.max()) < (1 << (62 - bits)):
        s = np.sort((key.astype(np.int64) << bits) | np.arange(n, dtype=np.int64))
        return s[_group_starts(s >> bits)] & ((1 << bits) - 1)
    order = np.argsort(key, kind="stable")
    return order[_group_starts(key[order])]


def _group_starts(sorted_keys: IntArray) -> BoolArray:
    """True where a run of equal keys begins (written into one array: ``np.r_`` costs more
    than the comparison at the runtime's sizes)."""
    starts = np.empty(sorted_keys.size, bool)
    starts[0] = True
    np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=starts[1:])
    return starts


class _RayTable:
    """The Bresenham cells of every ray from a cell to a cell at most ``reach`` away, once.

    Row ``(dr + reach) * (2 reach + 1) + dc + reach`` holds the cells of the ray (0, 0) ->
    (dr, dc) as flat offsets into a grid ``stride`` cells wide, so a ray from any origin is the
    origin's flat index plus a slice of :attr:`flat`. Built with :func:`_ray_cells`, one
    row of ``dr`` at a time (bounded temporaries), so the cells are Nav2's. Read-only and
    shared by every costmap of the same reach and width (:func:`_ray_table`).
    """

    def __init__(self, reach: int, stride: int) -> None:
        d = np.arange(-reach, reach + 1, dtype=np.int64)
        parts = []
        for dr0 in d:
            dr = np.full(d.size, dr0)
            _, _, _, rows, cols = _ray_cells(np.zeros_like(d), np.zeros_like(d), dr, d)
            parts.append((rows * stride + cols).astype(np.int32))
        dr, dc = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
        self.reach, self.side = reach, 2 * reach + 1
        self.flat = np.concatenate(parts)
        self.length = np.maximum(np.abs(dr), np.abs(dc)) + 1
        self.start = np.cumsum(self.length) - self.length

    @staticmethod
    def size(reach: int) -> int:
        """Cells the table holds for ``reach`` (at most (2 reach + 1)^2 (reach + 1))."""
        return (2 * reach + 1) ** 2 * (reach + 1)


_RAY_TABLE_MAX_CELLS = 8_000_000   # 32 MB of int32: a reach up to ~125 cells (6 m at 5 cm)


@functools.lru_cache(maxsize=4)
def _ray_table(reach: int, stride: int) -> _RayTable:
    return _RayTable(reach, stride)


# ---------------------------------------------------------------------------------------------
# Nav2's ray ends: the end point moved onto the window's edge, the length clipped in cells


def clip_to_window(o: np.ndarray, x: np.ndarray, y: np.ndarray, lo: tuple[float, float],
                   hi: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """End points (x, y) of rays from ``o`` moved onto the window [lo, hi) along their rays,
    as ``ObstacleLayer::raytraceFreespace`` does before tracing: the four tests in its order,
    the far edges pulled in by 1 mm."""
    x, y = x.astype(np.float64), y.astype(np.float64)
    a, b = x - o[0], y - o[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        m = x < lo[0]
        t = (lo[0] - o[0]) / a
        x, y = np.where(m, lo[0], x), np.where(m, o[1] + b * t, y)
        m = y < lo[1]
        t = (lo[1] - o[1]) / b
        x, y = np.where(m, o[0] + a * t, x), np.where(m, lo[1], y)
        m = x > hi[0]
        t = (hi[0] - o[0]) / a
        x, y = np.where(m, hi[0] - 0.001, x), np.where(m, o[1] + b * t, y)
        m = y > hi[1]
        t = (hi[1] - o[1]) / b
        x, y = np.where(m, o[0] + a * t, x), np.where(m, hi[1] - 0.001, y)
    return x, y


def clipped_steps(dr: IntArray, dc: IntArray, max_cells: int) -> IntArray:
    """Major-axis steps a ray of cell deltas (dr, dc) takes: ``Costmap2D::raytraceLine``'s
    ``min(int(scale * |d_major|), |d_major|)`` with ``scale = min(1, max_cells / |d|)``; the
    ray's cells are the first steps + 1 of its Bresenham line."""
    major = np.maximum(np.abs(dr), np.abs(dc))
    dist = np.hypot(dr, dc)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(dist == 0.0, 1.0, np.minimum(1.0, max_cells / dist))
    return np.minimum(np.floor(scale * major).astype(np.int64), major)
