"""What the camera sees at every pixel: the input of the RGB, ToF and teacher models.

The world (``world.py``) ray casts one ray per pixel and fills a :class:`SurfaceSample`
for the first surface (glass included) and one for the first opaque surface behind it.
All arrays are image shaped (H, W[, 3]); a ray that hits nothing has depth = inf,
material = -1, obj = -1 and cls = 255.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SurfaceSample:
    depth: np.ndarray  # (H, W) float32 z-depth in the camera optical frame, metres
    range: np.ndarray  # (H, W) float32 distance along the ray from the camera centre, metres
    point: np.ndarray  # (H, W, 3) float32 world point
    normal: np.ndarray  # (H, W, 3) float32 world unit normal, facing the camera
    cos_incidence: np.ndarray  # (H, W) float32 |cos| of the angle between ray and normal
    material: np.ndarray  # (H, W) int16 material id (materials.TABLE), -1 = miss
    obj: np.ndarray  # (H, W) int32 object id, -1 = miss
    cls: np.ndarray  # (H, W) uint8 semantic class id, 255 = miss
    uv: np.ndarray  # (H, W, 2) float32 surface coordinates in metres (for textures)

    @property
    def hit(self) -> np.ndarray:
        return self.material >= 0


@dataclass
class Light:
    position: np.ndarray  # (3,) world, metres
    intensity: float  # radiant intensity, arbitrary linear units (1.0 ~ office ceiling light)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass
class View:
    """One rendered view: surfaces, rays and the lighting of the scene at that instant."""

    primary: SurfaceSample  # first surface along each ray, glass included
    behind: SurfaceSample  # first opaque surface (== primary where primary is not glass)
    ray_dirs: np.ndarray  # (H, W, 3) float32 unit ray directions in the world frame
    cam_position: np.ndarray  # (3,) world
    lights: list[Light]
    ambient: float  # ambient light level
    frame_index: int
    time_s: float
