"""The local costmap's parameters (:class:`CostmapConfig`), checked on construction.

Apart from :mod:`distill.runtime.costmap` so that each reads in one sitting; the costmap
re-exports it. Nav2's names and defaults where Nav2 has them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from distill.core.errors import InputError


@dataclass
class CostmapConfig:
    """Local costmap parameters (Nav2 names and defaults where Nav2 has them)."""

    width_cells: int = 120
    height_cells: int = 120
    resolution: float = 0.05  # metres per cell
    obstacle_max_range: float = 2.5  # marks only points closer than this to the sensor
    raytrace_max_range: float = 3.0  # clearing rays are clipped to this length
    inflation_radius: float = 0.55
    cost_scaling_factor: float = 10.0
    inscribed_radius: float = 0.2
    footprint_radius: float = 0.2  # circle freed around the robot after marking
    track_unknown: bool = False  # new cells start 255 (True) or 0 free (False, Nav2 default)
    # class-aware inflation (our own layer; Nav2 has none): class id -> inflation radius (m)
    # for cells marked with that class; cells without a class use inflation_radius
    class_radii: dict[int, float] | None = None
    # corridor-width inflation: the radius follows the free width measured across the robot
    # (radius = corridor_fraction * width / 2, within [corridor_min, corridor_max])
    corridor_inflation: bool = False
    corridor_fraction: float = 0.3
    corridor_min: float = 0.05
    corridor_max: float = 0.5
    # False (the default): a LiDAR ray clears only the LiDAR's own marks (Nav2's separate
    # obstacle layer for the scan and voxel layer for the depth camera), so a pane the scan
    # passes through, a box under the scan plane or a board above it stays marked by depth
    # until a depth ray passes through it; True: one layer that every sensor clears (one
    # ObstacleLayer with both observation sources; docs/runtime.md, "Who clears what")
    lidar_clears_depth: bool = False
    # class ids whose marks no ray clears (safeguards.glass_keep: a pane the glass rule placed
    # stays when, closer in, depth looks through it): a layer of their own (owner bit KEPT)
    # that only the window, the footprint and a recovery's clear() empty
    keep_classes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("width_cells", "height_cells"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        for f in fields(self):
            if f.name in ("width_cells", "height_cells", "track_unknown", "class_radii",
                          "corridor_inflation", "lidar_clears_depth", "keep_classes"):
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.number) \
                    or not math.isfinite(v) or v < 0:
                raise InputError(f"{f.name} must be a finite number >= 0, got {v!r}")
        for name in ("resolution", "obstacle_max_range", "raytrace_max_range"):
            if getattr(self, name) <= 0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.keep_classes is not None:
            kept = tuple(int(v) for v in self.keep_classes)
            if any(not 0 <= v < 255 for v in kept):
                raise InputError(f"keep_classes: class ids 0..254, got {self.keep_classes}")
            self.keep_classes = kept
        if self.inflation_radius < self.inscribed_radius:
            raise InputError(f"inflation_radius ({self.inflation_radius}) must be >= "
                             f"inscribed_radius ({self.inscribed_radius})")
        if not isinstance(self.track_unknown, bool | np.bool_):
            raise InputError(f"track_unknown must be a bool, got {self.track_unknown!r}")
        if not isinstance(self.lidar_clears_depth, bool | np.bool_):
            raise InputError(f"lidar_clears_depth must be a bool, got "
                             f"{self.lidar_clears_depth!r}")
        if not isinstance(self.corridor_inflation, bool | np.bool_):
            raise InputError(f"corridor_inflation must be a bool, got "
                             f"{self.corridor_inflation!r}")
        if self.class_radii is not None:
            radii = dict(self.class_radii)
            bad = {k: v for k, v in radii.items()
                   if not (0 <= int(k) < 255) or not (math.isfinite(float(v)) and v >= 0)}
            if bad:
                raise InputError(f"class_radii: class ids 0..254 to radii >= 0 m, got {bad}")
            self.class_radii = {int(k): float(v) for k, v in radii.items()}
        if not self.corridor_min <= self.corridor_max:
            raise InputError(f"corridor_min ({self.corridor_min}) must be <= corridor_max "
                             f"({self.corridor_max})")
