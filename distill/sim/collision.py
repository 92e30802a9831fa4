"""The robot's circular footprint against the world's true geometry.

Boxes (walls, pillars, furniture) and vertical cylinders of the scene, pedestrians included,
that reach into the robot's height ``[0, robot_height]`` count; the floor (and floor
slabs of class floor, a polished stretch) and anything wholly above the robot do not. The
clearance is the distance from the footprint's edge to the nearest such obstacle in the
plane (negative: overlap). :func:`nearest_obstacle` names what a failed episode hit or
stopped at.
"""

from __future__ import annotations

import numpy as np

from distill.core.classes import CLASSES, FLOOR, GLASS, PERSON, WALL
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
        tall = (lo[:, 2] < robot_height) & (hi[:, 2] > 0.0) & (prims.box_class != FLOOR)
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


def obstacle_kind(cls: int, z0: float, z1: float, scan_height: float) -> str:
    """What an obstacle is to the robot's sensors: ``glass`` (the LiDAR passes through it),
    ``pedestrian``, ``low obstacle`` (wholly under the LiDAR's scan plane), ``board`` (wholly
    above it, on legs), ``wall``, or its class name (``furniture``, ``other``)."""
    if cls == GLASS:
        return "glass"
    if cls == PERSON:
        return "pedestrian"
    if z1 < scan_height:
        return "low obstacle"
    if z0 > scan_height:
        return "board"
    return "wall" if cls == WALL else CLASSES[cls]


def nearest_obstacle(scene: Scene, t: float, pose: tuple[float, float, float], radius: float,
                     robot_height: float = 0.5, person_clearance: float = 0.0,
                     scan_height: float = 0.2, ahead: bool = False) -> tuple[float, str]:
    """(clearance in metres, :func:`obstacle_kind`) of the obstacle nearest the footprint at
    ``pose`` (x, y, yaw); with ``ahead`` only obstacles in front of the robot (within 90
    degrees of its heading) count where there are any: what a stopped robot faces."""
    x, y, yaw = (float(v) for v in pose)
    prims = scene.primitives(t, (x, y), person_clearance)
    cand: list[tuple[float, float, float, int, float, float]] = []   # d, px, py, cls, z0, z1
    lo, hi = prims.box_min, prims.box_max
    for i in np.flatnonzero((lo[:, 2] < robot_height) & (hi[:, 2] > 0.0)
                            & (prims.box_class != FLOOR)) if len(lo) else ():
        px = min(max(x, float(lo[i, 0])), float(hi[i, 0]))
        py = min(max(y, float(lo[i, 1])), float(hi[i, 1]))
        cand.append((float(np.hypot(px - x, py - y)), px, py, int(prims.box_class[i]),
                     float(lo[i, 2]), float(hi[i, 2])))
    cyl = prims.cyl
    for i in np.flatnonzero((cyl[:, 3] < robot_height) & (cyl[:, 4] > 0.0)) if len(cyl) else ():
        cx, cy, r = (float(v) for v in cyl[i, :3])
        d = float(np.hypot(cx - x, cy - y))
        cand.append((d - r, cx, cy, int(prims.cyl_class[i]), float(cyl[i, 3]),
                     float(cyl[i, 4])))
    if not cand:
        return float("inf"), "none"
    if ahead:
        front = [c for c in cand if (c[1] - x) * np.cos(yaw) + (c[2] - y) * np.sin(yaw) > 0]
        cand = front or cand
    d, _, _, cls, z0, z1 = min(cand)
    return d - radius, obstacle_kind(cls, z0, z1, scan_height)
