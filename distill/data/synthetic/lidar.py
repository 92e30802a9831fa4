"""The simulated planar LiDAR: glass is transparent to it, it sees only what crosses its
scan plane (legs of tables and people), and weak returns from dark far surfaces are lost."""

from __future__ import annotations

import numpy as np

from distill.data.framestore import Lidar
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.raycast import Primitives, cast_small
from distill.data.synthetic.rig import RigConfig


def simulate_scan(prims: Primitives, lidar: Lidar, T_world_lidar: np.ndarray, cfg: RigConfig,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Ranges (REP-117: +inf no return) and the class hit by each beam (255 = none)."""
    a = lidar.angles.astype(np.float64)
    d_l = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1)
    dirs = (d_l @ T_world_lidar[:3, :3].T).astype(np.float32)
    origin = T_world_lidar[:3, 3].astype(np.float32)
    _, opaque = cast_small(prims, origin, dirs, transparent_visible=False)
    t = opaque.t.astype(np.float64)
    obj = opaque.obj
    hit = np.isfinite(t) & (obj >= 0)
    mats = prims.object_material()
    refl = np.where(hit, TABLE.ir_albedo[mats[np.maximum(obj, 0)]], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        signal = refl / np.maximum(t, 1e-3) ** 2
    ok = hit & (signal >= cfg.lidar_min_signal) & (t >= lidar.range_min) & (t <= lidar.range_max)
    noisy = np.clip(t + rng.normal(0, cfg.lidar_range_noise, t.shape), lidar.range_min,
                    lidar.range_max)
    ranges = np.where(ok, noisy, np.inf)
    cls = np.where(ok, prims.object_class()[np.maximum(obj, 0)], 255).astype(np.uint8)
    return ranges.astype(np.float32), cls
