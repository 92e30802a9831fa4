"""The true static occupancy of a synthetic scene within the costmap height band."""

from __future__ import annotations

import numpy as np

from distill.data.occupancy_map import FREE, OCCUPIED, OccupancyMap
from distill.data.synthetic.scene import Scene
from distill.data.true_occupancy import Grid, in_band, rasterise_boxes, rasterise_circles


def static_map(scene: Scene, resolution: float = 0.05,
               band: tuple[float, float] = (0.05, 2.0)) -> OccupancyMap:
    """Every static box and cylinder overlapping the band, rasterised conservatively, on the
    world lattice of ``resolution`` (cell edges at multiples of it, as the costmap's).

    The bounds are widened outward to the lattice: a map offset from it would be resampled
    onto a costmap window by "any overlapped cell" and so widen every obstacle by a cell.
    """
    xmin, ymin, xmax, ymax = scene.bounds
    xmin, ymin = (float(np.floor(v / resolution + 1e-6)) * resolution for v in (xmin, ymin))
    shape = (int(np.ceil((ymax - ymin) / resolution)), int(np.ceil((xmax - xmin) / resolution)))
    grid = Grid((xmin, ymin), shape, resolution)
    keep = in_band(scene.box_min[:, 2], scene.box_max[:, 2], band)
    occ = rasterise_boxes(grid, scene.box_min[keep, :2], scene.box_max[keep, :2])
    if len(scene.cyl):
        kc = in_band(scene.cyl[:, 3], scene.cyl[:, 4], band)
        occ |= rasterise_circles(grid, scene.cyl[kc, :2], scene.cyl[kc, 2])
    cells = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    return OccupancyMap(cells, resolution, (xmin, ymin, 0.0))
