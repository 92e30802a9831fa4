"""Nav2's inflation costs, the cost scale and the OccupancyGrid mapping, for the costmap.

Costs: 0 free, 1..252 inflated, 253 inscribed, 254 lethal, 255 no information (the constants
below; :mod:`distill.runtime.costmap` re-exports them with every other name here).
:func:`inflation_costs` applies the rules of ``nav2_costmap_2d``'s
``InflationLayer::computeCost`` and ``Costmap2D::cellDistance`` exactly, in double precision,
but on an exact Euclidean distance transform instead of Nav2's wavefront (which keeps the
first source to reach a cell, not always the nearest). The costs come from one table per
setting (:func:`cost_table`), which other distance transforms (the tests' and the
benchmarks' wavefronts) read too, so they agree wherever they agree on the squared distance.
:func:`to_occupancy_grid` is Nav2's cost -> nav_msgs/OccupancyGrid table.

Apart from the costmap so that each reads in one sitting; the costmap imports this module,
so it imports nothing from the costmap. Imports numpy and OpenCV only (onboard runtime).
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
import numpy.typing as npt

from distill.core.errors import InputError

FREE_SPACE = 0
MAX_NON_OBSTACLE = 252
INSCRIBED = 253
LETHAL = 254
NO_INFORMATION = 255

BoolArray = npt.NDArray[np.bool_]


# ---------------------------------------------------------------------------------------------
# Inflation


def _check_mask(lethal: npt.ArrayLike) -> BoolArray:
    m = np.asarray(lethal)
    if m.ndim != 2:
        raise InputError(f"lethal must be a 2-D mask, got shape {m.shape}")
    return m.astype(bool, copy=False)


def cell_radius(radius: float, resolution: float) -> int:
    """Nav2's ``Costmap2D::cellDistance``: ``ceil(radius / resolution)`` cells, in double
    precision (0.53 m at 0.05 m cells: 11 cells, not 10.6)."""
    return int(max(0.0, math.ceil(radius / resolution)))


@functools.lru_cache(maxsize=16)
def _cost_lut(max_sq: int, resolution: float, inscribed_radius: float,
              cost_scaling_factor: float) -> npt.NDArray[np.uint8]:
    """Cost for every squared cell distance 0..max_sq+1 (the last entry, 0, is 'beyond').

    Nav2's ``InflationLayer::computeCost`` entry by entry, in double precision as Nav2 has
    it: ``d`` the distance in cells (the square root of an integer, correctly rounded, as
    Nav2's ``hypot`` of the cell offsets), 254 at ``d == 0``, 253 where ``d * resolution <=
    inscribed_radius`` (no tolerance: at 0.30 m and 0.05 m cells, 6 * 0.05 is just above
    0.30 and that ring gets 251), else ``(unsigned char) (252 * exp(-k (d * resolution -
    inscribed_radius)))``. Only squared distances up to ``max_sq`` (``cell_radius**2``) are
    inflated, as Nav2 enqueues a cell only when ``d <= cellDistance(inflation_radius)``.

    Both inflation implementations read costs from this table, so they agree exactly whenever
    they agree on the (integer) squared distance to the nearest lethal cell. Cached per
    setting (every costmap update reads it; treat the array as read-only).
    """
    lut = np.zeros(max_sq + 2, np.uint8)
    lut[0] = LETHAL
    for sq in range(1, max_sq + 1):
        d_m = math.sqrt(sq) * resolution
        if d_m <= inscribed_radius:
            lut[sq] = INSCRIBED
        else:
            lut[sq] = int(MAX_NON_OBSTACLE * math.exp(-cost_scaling_factor
                                                      * (d_m - inscribed_radius)))
    lut.flags.writeable = False   # shared by the cache
    return lut


def _max_sq(resolution: float, inflation_radius: float) -> int:
    return cell_radius(inflation_radius, resolution) ** 2


def cost_table(resolution: float, inscribed_radius: float, inflation_radius: float,
               cost_scaling_factor: float) -> tuple[npt.NDArray[np.uint8], int]:
    """(Nav2 cost per squared cell distance, the largest inflated squared distance): the
    table :func:`inflation_costs` reads, for other distance transforms to read too (entry
    ``max_sq + 1`` is 0, beyond)."""
    max_sq = _max_sq(resolution, inflation_radius)
    return _cost_lut(max_sq, resolution, inscribed_radius, cost_scaling_factor), max_sq


def inflation_costs(lethal: npt.ArrayLike, resolution: float, inscribed_radius: float,
                    inflation_radius: float, cost_scaling_factor: float) -> npt.NDArray[np.uint8]:
    """Nav2 inflation costs (uint8) of every cell from an exact Euclidean distance transform.

    254 on lethal cells, 253 within ``inscribed_radius``, ``int(252 * exp(-k (d - r_ins)))``
    out to ``ceil(inflation_radius / resolution)`` cells, 0 beyond; ``d`` is the distance
    between cell centres in metres (Nav2's exact comparisons: :func:`_cost_lut`).
    OpenCV's ``DIST_MASK_PRECISE`` is exact; its float32 distance is turned back into the
    integer squared distance, which indexes a cost table.
    """
    m = _check_mask(lethal)
    out = np.zeros(m.shape, np.uint8)
    if not m.any():
        return out
    dist = cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    max_sq = _max_sq(resolution, inflation_radius)
    lut = _cost_lut(max_sq, resolution, inscribed_radius, cost_scaling_factor)
    # float32 is exact here: dist is the root of an integer below (max_sq + 1) ~ 10^2..10^4
    d = np.minimum(dist, np.float32(math.sqrt(max_sq + 1)))
    sq = np.minimum(np.rint(d * d), np.float32(max_sq + 1)).astype(np.intp)
    return lut[sq]


# ---------------------------------------------------------------------------------------------
# OccupancyGrid


def _occupancy_lut() -> npt.NDArray[np.int8]:
    c = np.arange(256)
    lut = 1 + 97 * (c - 1) // 251
    lut[0] = 0
    lut[INSCRIBED] = 99
    lut[LETHAL] = 100
    lut[NO_INFORMATION] = -1
    return lut.astype(np.int8)


_OCCUPANCY_LUT = _occupancy_lut()


def to_occupancy_grid(costs: npt.ArrayLike) -> npt.NDArray[np.int8]:
    """Costmap costs -> nav_msgs/OccupancyGrid values (Nav2's costmap_2d_publisher table).

    0 -> 0, 1..252 -> 1 + 97 (c - 1) // 251, 253 -> 99, 254 -> 100, 255 -> -1; same shape.
    """
    c = np.asarray(costs)
    if c.dtype != np.uint8:
        raise InputError(f"costs must be uint8, got {c.dtype}")
    return _OCCUPANCY_LUT[c]
