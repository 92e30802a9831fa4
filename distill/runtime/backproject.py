"""Back-projection of fused depth into an obstacle cloud in the robot base frame.

Optical frame (x right, y down, z forward): ``X = (u - cx) z / fx``, ``Y = (v - cy) z / fy``,
``Z = z``, then ``T_base_camera``. Pixels may be taken on a stride (:func:`auto_stride`
keeps their spacing within half a costmap cell). The per-pixel rays (and their product
with the rotation) are computed once per intrinsics, so a frame costs one multiply-add per
coordinate. Points
outside the height band ``[z_min, z_max]`` of the base frame are dropped; optional voxel
down-sampling keeps one point per occupied voxel. The cloud is also packed as ROS
``sensor_msgs/PointCloud2`` xyz float32 bytes (point_step 12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.core.errors import InputError


@dataclass
class CloudConfig:
    z_min: float = 0.05     # height band in the base frame (m)
    z_max: float = 2.0
    voxel: float | None = None   # voxel edge (m) for down-sampling; None keeps every point
    stride: int | None = None    # every stride-th pixel in u and v; None: auto (below)

    def __post_init__(self) -> None:
        if not self.z_min < self.z_max:
            raise InputError(f"cloud: need z_min < z_max, got {self.z_min}, {self.z_max}")
        if self.voxel is not None and not self.voxel > 0:
            raise InputError(f"cloud.voxel must be > 0 or null, got {self.voxel}")
        if self.stride is not None and self.stride < 1:
            raise InputError(f"cloud.stride must be >= 1 or null, got {self.stride}")


def auto_stride(K: np.ndarray, cell: float, max_range: float) -> int:
    """The largest pixel stride whose spacing at ``max_range`` stays within half a costmap
    cell (a 640x576 ToF frame with fx ~ 420 and 5 cm cells at 2.5 m: 4). Thin structures
    seen by a single pixel column can still be missed: set ``cloud.stride=1`` to keep every
    pixel."""
    fx = float(np.asarray(K)[0, 0])
    return max(1, int(0.5 * cell * fx / max(max_range, 1e-6)))


class BackProjector:
    """Precomputed rays for one depth grid, intrinsics and extrinsics."""

    def __init__(self, K: np.ndarray, shape: tuple[int, int], T_base_camera: np.ndarray,
                 cfg: CloudConfig | None = None):
        self.cfg = cfg or CloudConfig()
        h, w = shape
        s = self.cfg.stride or 1
        v, u = np.mgrid[0:h:s, 0:w:s].astype(np.float32)
        K = np.asarray(K, np.float64)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1],
                         np.ones_like(u)], -1).reshape(-1, 3)
        T = np.asarray(T_base_camera, np.float64)
        # base-frame point = z * (R @ ray) + t
        self.dirs = (rays @ T[:3, :3].T).astype(np.float32)      # (N, 3)
        self.origin = T[:3, 3].astype(np.float32)
        self.dirs_z = np.ascontiguousarray(self.dirs[:, 2])   # the height test reads only z
        self.shape = (h, w)
        self.sel = (slice(0, h, s), slice(0, w, s))
        self.raised_dropped = 0   # points the last call's ``raised`` test dropped

    def points(self, depth: np.ndarray, source: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """(N, 3) float32 base-frame points of pixels with depth > 0 inside the height band,
        and their source codes (when ``source`` is given)."""
        pts, (src,) = self.points_with(depth, source)
        return pts, src

    def points_with(self, depth: np.ndarray, *maps: np.ndarray | None,
                    with_index: bool = False,
                    raised: tuple[np.ndarray, float] | None = None):
        """Like :meth:`points`, carrying any per-pixel maps (source, class labels) along:
        ``(points, maps)``, and with ``with_index`` also each point's pixel as a flat index
        into the (strided) grid: ``(points, maps, index)``. ``raised=(mask, z)``: the pixels
        of ``mask`` need a height of at least ``z`` (the floor-plane test of learned depth)."""
        if depth.shape != self.shape:
            raise InputError(f"depth {depth.shape} does not match the grid {self.shape}")
        z = depth[self.sel].reshape(-1)
        keep = np.flatnonzero((z > 0) & (z < np.inf))   # NaN fails both tests
        zk = z[keep]
        height = self.dirs_z[keep] * zk + self.origin[2]
        band = (height >= self.cfg.z_min) & (height <= self.cfg.z_max)
        self.raised_dropped = 0
        if raised is not None:
            mask, z_raised = raised
            low = mask[self.sel].reshape(-1)[keep] & (height < z_raised) & band
            self.raised_dropped = int(np.count_nonzero(low))
            band &= ~low
        idx, zk = keep[band], zk[band]
        pts = self.dirs[idx] * zk[:, None] + self.origin
        out = [None if m is None else m[self.sel].reshape(-1)[idx] for m in maps]
        if self.cfg.voxel is not None and len(pts):
            keys = np.floor(pts / self.cfg.voxel).astype(np.int64)
            _, first = np.unique(keys, axis=0, return_index=True)
            first.sort()
            pts = pts[first]
            out = [None if m is None else m[first] for m in out]
            idx = idx[first]
        if with_index:
            return pts.astype(np.float32), out, idx
        return pts.astype(np.float32), out


def pointcloud2(points: np.ndarray, frame_id: str = "base_link") -> dict:
    """sensor_msgs/PointCloud2 fields for an xyz float32 cloud (height 1, dense)."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    return {"header": {"frame_id": frame_id}, "height": 1, "width": int(len(pts)),
            "fields": [{"name": n, "offset": 4 * i, "datatype": 7, "count": 1}
                       for i, n in enumerate("xyz")],
            "is_bigendian": False, "point_step": 12, "row_step": 12 * int(len(pts)),
            "data": pts.tobytes(), "is_dense": True}
