"""The robot's circular footprint against the world's true geometry.

Boxes (walls, pillars, furniture) and vertical cylinders of the scene, pedestrians included,
that reach into the robot's height ``[0, robot_height]`` count; the floor and anything wholly
above the robot do not. The clearance is the distance from the footprint's edge to the
nearest such obstacle in the plane (negative: overlap).
"""

from __future__ import annotations

import numpy as np

from distill.data.synthetic.scene import Scene


def clearance(scene: Scene, t: float, xy: tuple[float, float], radius: float,
              robot_height: float = 0.5, person_clearance: float = 0.0) -> float:
    """Metres between the footprint (centre ``xy``, ``radius``) and the nearest obstacle;
    pedestrians step aside from the robot as the renderer has them (``person_clearance``)."""
    prims = scene.primitives(t, (float(xy[0]), float(xy[1])), person_clearance)
    x, y = float(xy[0]), float(xy[1])
    best = np.inf
    lo, hi = prims.box_min, prims.box_max
    if len(lo):
        tall = (lo[:, 2] < robot_height) & (hi[:, 2] > 0.0)
        dx = np.maximum(np.maximum(lo[tall, 0] - x, x - hi[tall, 0]), 0.0)
        dy = np.maximum(np.maximum(lo[tall, 1] - y, y - hi[tall, 1]), 0.0)
        if tall.any():
            best = float(np.hypot(dx, dy).min())
    cyl = prims.cyl
    if len(cyl):
        tall = (cyl[:, 3] < robot_height) & (cyl[:, 4] > 0.0)
        if tall.any():
            d = np.hypot(cyl[tall, 0] - x, cyl[tall, 1] - y) - cyl[tall, 2]
            best = min(best, float(d.min()))
    return best - radius


def collides(scene: Scene, t: float, xy: tuple[float, float], radius: float,
             robot_height: float = 0.5, person_clearance: float = 0.0) -> bool:
    """Whether the footprint overlaps an obstacle."""
    return clearance(scene, t, xy, radius, robot_height, person_clearance) < 0.0
