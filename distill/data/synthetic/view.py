"""Rendering a :class:`~distill.data.synthetic.surface.View`: per-pixel ray casting from a
camera pose, with screen-space culling of primitives, into primary and behind-glass surfaces."""

from __future__ import annotations

import numpy as np

from distill.data.framestore import Camera
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.raycast import Hits, Primitives, cast, surface_normals
from distill.data.synthetic.surface import Light, SurfaceSample, View

_NEAR = 0.02


def screen_rects(prims: Primitives, cam: Camera, T_cam_world: np.ndarray
                 ) -> list[tuple[int, int, int, int] | None]:
    """Pixel rectangle each box and cylinder can cover; None = test everywhere."""
    lo = np.concatenate([prims.box_min, np.stack([prims.cyl[:, 0] - prims.cyl[:, 2],
                                                  prims.cyl[:, 1] - prims.cyl[:, 2],
                                                  prims.cyl[:, 3]], -1)])
    hi = np.concatenate([prims.box_max, np.stack([prims.cyl[:, 0] + prims.cyl[:, 2],
                                                  prims.cyl[:, 1] + prims.cyl[:, 2],
                                                  prims.cyl[:, 4]], -1)])
    corners = np.stack([np.where(np.array(m)[None, :], hi, lo)
                        for m in np.ndindex(2, 2, 2)], 1).astype(np.float64)  # (N, 8, 3)
    pc = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = pc[..., 2]
    out: list[tuple[int, int, int, int] | None] = []
    all_front = (z > _NEAR).all(1)
    all_behind = (z <= _NEAR).all(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.fx * pc[..., 0] / z + cam.cx
        v = cam.fy * pc[..., 1] / z + cam.cy
    for i in range(len(pc)):
        if all_behind[i]:
            out.append((0, 0, 0, 0))
        elif not all_front[i]:
            out.append(None)
        else:
            c0 = int(max(0, np.floor(u[i].min())))
            c1 = int(min(cam.width, np.ceil(u[i].max()) + 1))
            r0 = int(max(0, np.floor(v[i].min())))
            r1 = int(min(cam.height, np.ceil(v[i].max()) + 1))
            out.append((r0, r1, c0, c1))
    return out


def _sample(prims: Primitives, hits: Hits, origin: np.ndarray, dirs: np.ndarray,
            optical_z: np.ndarray) -> SurfaceSample:
    t, obj = hits.t, hits.obj
    hit = obj >= 0
    t_safe = np.where(hit, t, 0).astype(np.float32)
    point = origin + t_safe[..., None] * dirs
    normal, uv = surface_normals(prims, point, dirs, obj)
    mats, classes = prims.object_material(), prims.object_class()
    safe = np.maximum(obj, 0)
    cos_i = np.abs(normal[..., 0] * dirs[..., 0] + normal[..., 1] * dirs[..., 1]
                   + normal[..., 2] * dirs[..., 2]).astype(np.float32)
    return SurfaceSample(
        depth=np.where(hit, t * optical_z, np.inf).astype(np.float32),
        range=np.where(hit, t, np.inf).astype(np.float32),
        point=point.astype(np.float32), normal=normal, cos_incidence=cos_i,
        material=np.where(hit, mats[safe], -1).astype(np.int16),
        obj=obj.astype(np.int32),
        cls=np.where(hit, classes[safe], 255).astype(np.uint8), uv=uv)


def _behind(prims: Primitives, opaque: Hits, origin: np.ndarray, dirs: np.ndarray,
            optical_z: np.ndarray, primary: SurfaceSample, glass_idx: np.ndarray
            ) -> SurfaceSample:
    """The first opaque surface: the primary one except at glass pixels, which are sampled
    from the opaque buffer (only those, since glass rarely covers most of the image)."""
    if glass_idx.size == 0:
        return primary
    sub = _sample(prims, Hits(opaque.t.reshape(-1)[glass_idx], opaque.obj.reshape(-1)[glass_idx]),
                  origin, dirs.reshape(-1, 3)[glass_idx], optical_z.reshape(-1)[glass_idx])
    out = {}
    for name in ("depth", "range", "point", "normal", "cos_incidence", "material", "obj",
                 "cls", "uv"):
        a = getattr(primary, name).copy()
        flat = a.reshape(-1, *a.shape[2:])
        flat[glass_idx] = getattr(sub, name)
        out[name] = a
    return SurfaceSample(**out)


def render_view(prims: Primitives, cam: Camera, T_world_cam: np.ndarray,
                rays_optical: np.ndarray, lights: list[Light], ambient: float,
                frame_index: int, time_s: float) -> View:
    R, o = T_world_cam[:3, :3], T_world_cam[:3, 3].astype(np.float32)
    dirs = (rays_optical @ R.T.astype(np.float32)).astype(np.float32)
    T_cam_world = np.linalg.inv(T_world_cam)
    rects = screen_rects(prims, cam, T_cam_world)
    near, opaque = cast(prims, o, dirs, rects)
    oz = rays_optical[..., 2]
    primary = _sample(prims, near, o, dirs, oz)
    glass = primary.hit & TABLE.transparent[np.maximum(primary.material, 0)]
    behind = _behind(prims, opaque, o, dirs, oz, primary, np.flatnonzero(glass))
    return View(primary=primary, behind=behind, ray_dirs=dirs, cam_position=o, lights=lights,
                ambient=ambient, frame_index=frame_index, time_s=time_s)
