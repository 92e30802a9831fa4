"""A vectorised ray caster over the synthetic world's primitives.

Primitives: the floor (z = 0) and ceiling planes, axis-aligned boxes and vertical cylinders
(with caps). That is enough for corridors, glass walls, furniture, table legs and people.

Two depth buffers are kept in one pass: the nearest surface of any kind and the nearest
*opaque* surface, so glass (transparent material) yields both what the camera sees first and
what lies behind it, and the LiDAR (to which glass is transparent) uses the opaque buffer.

For camera images each primitive is tested only on the pixel rectangle its bounding box
projects to (screen-space culling); rays of a planar LiDAR are few and test everything.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.data.synthetic.materials import TABLE

FLOOR_ID, CEILING_ID = 0, 1
_EPS = 1e-4


@dataclass
class Primitives:
    """Everything in the world at one instant (static scene plus moving objects)."""

    box_min: np.ndarray  # (Nb, 3)
    box_max: np.ndarray  # (Nb, 3)
    box_material: np.ndarray  # (Nb,) int16
    box_class: np.ndarray  # (Nb,) uint8
    cyl: np.ndarray  # (Nc, 5): cx, cy, radius, z0, z1
    cyl_material: np.ndarray  # (Nc,) int16
    cyl_class: np.ndarray  # (Nc,) uint8
    floor_material: int
    floor_class: int
    ceiling_height: float
    ceiling_material: int
    ceiling_class: int

    @property
    def num_boxes(self) -> int:
        return len(self.box_min)

    def object_material(self) -> np.ndarray:
        return np.concatenate([[self.floor_material, self.ceiling_material],
                               self.box_material, self.cyl_material]).astype(np.int16)

    def object_class(self) -> np.ndarray:
        return np.concatenate([[self.floor_class, self.ceiling_class],
                               self.box_class, self.cyl_class]).astype(np.uint8)


@dataclass
class Hits:
    """Nearest hits along a set of rays (any leading shape); obj = -1 where nothing is hit."""

    t: np.ndarray  # ray parameter (distance for unit directions); inf = miss
    obj: np.ndarray  # int32 object id: 0 floor, 1 ceiling, 2.. boxes, then cylinders


def _new_buffers(shape: tuple[int, ...]) -> list[np.ndarray]:
    return [np.full(shape, np.inf, np.float32), np.full(shape, -1, np.int32)]


def _update(buf: list[np.ndarray], sl, t: np.ndarray, obj: int) -> None:
    tb, ob = buf[0][sl], buf[1][sl]
    closer = t < tb
    tb[closer] = t[closer]
    ob[closer] = obj


def _box_t(o: np.ndarray, invd: tuple[np.ndarray, ...], bmin, bmax) -> np.ndarray:
    """Entry distance of rays into an AABB (slab test); inf where missed.

    ``invd`` holds the per-axis inverse directions as separate arrays: reductions over a
    trailing axis of length 3 are slow in NumPy, elementwise min/max over planes are not.
    """
    tmin = tmax = None
    for k in range(3):
        t1 = (bmin[k] - o[k]) * invd[k]
        t2 = (bmax[k] - o[k]) * invd[k]
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        tmin = lo if tmin is None else np.maximum(tmin, lo)
        tmax = hi if tmax is None else np.minimum(tmax, hi)
    t = np.where(tmin > _EPS, tmin, tmax)
    return np.where((tmax >= tmin) & (t > _EPS), t, np.float32(np.inf))


def _cyl_t(o: np.ndarray, d: np.ndarray, c) -> np.ndarray:
    """Nearest hit with a vertical capped cylinder c = (cx, cy, r, z0, z1); inf where missed.

    The five parameters may be scalars or arrays broadcasting against the rays."""
    cx, cy, r, z0, z1 = c
    ox, oy = o[..., 0] - cx, o[..., 1] - cy
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    k = ox * ox + oy * oy - r * r
    disc = b * b - a * k
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        t_side = np.where(disc >= 0, (-b - sq) / np.maximum(a, 1e-12), np.inf)
        z = o[..., 2] + t_side * dz
        t_side = np.where((t_side > _EPS) & (z >= z0) & (z <= z1), t_side, np.inf)
        best = t_side
        for zc in (z0, z1):
            tc = (zc - o[..., 2]) / np.where(np.abs(dz) < 1e-12, 1e-12, dz)
            px, py = ox + tc * dx, oy + tc * dy
            ok = (tc > _EPS) & (px * px + py * py <= r * r)
            best = np.minimum(best, np.where(ok, tc, np.inf))
    return best.astype(np.float32)


def _plane_t(o: np.ndarray, d: np.ndarray, z: float) -> np.ndarray:
    dz = d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[..., 2]) / dz
    return np.where((t > _EPS) & np.isfinite(t), t, np.inf).astype(np.float32)


def cast(prims: Primitives, origin: np.ndarray, dirs: np.ndarray,
         rects: list[tuple[int, int, int, int] | None] | None = None,
         transparent_visible: bool = True) -> tuple[Hits, Hits]:
    """Cast rays from one origin; returns (nearest any surface, nearest opaque surface).

    ``dirs`` is (..., 3) of unit vectors. ``rects`` optionally gives, per box then cylinder,
    the (r0, r1, c0, c1) sub-rectangle of a 2-D ray grid the primitive can cover (None:
    everywhere, "skip" by an empty rectangle); without it every ray is tested.
    With ``transparent_visible=False`` glass is ignored entirely (both results opaque).
    """
    o = np.asarray(origin, np.float32)
    shape = dirs.shape[:-1]
    near, opaque = _new_buffers(shape), _new_buffers(shape)
    full = (slice(None),) * len(shape)
    for plane_z, obj in ((0.0, FLOOR_ID), (prims.ceiling_height, CEILING_ID)):
        t = _plane_t(o, dirs, plane_z)
        _update(near, full, t, obj)
        _update(opaque, full, t, obj)
    safe = np.where(np.abs(dirs) < 1e-12, np.float32(1e-12), dirs).astype(np.float32)
    invd = tuple(np.ascontiguousarray(1.0 / safe[..., k]) for k in range(3))
    transparent = TABLE.transparent
    nb = prims.num_boxes
    for i in range(nb + len(prims.cyl)):
        sl = full
        if rects is not None:
            rect = rects[i]
            if rect is not None:
                r0, r1, c0, c1 = rect
                if r1 <= r0 or c1 <= c0:
                    continue
                sl = (slice(r0, r1), slice(c0, c1))
        if i < nb:
            t = _box_t(o, tuple(a[sl] for a in invd), prims.box_min[i], prims.box_max[i])
            mat = prims.box_material[i]
        else:
            t = _cyl_t(o, dirs[sl], prims.cyl[i - nb])
            mat = prims.cyl_material[i - nb]
        obj = 2 + i
        if transparent[mat]:
            if transparent_visible:
                _update(near, sl, t, obj)
        else:
            _update(near, sl, t, obj)
            _update(opaque, sl, t, obj)
    return Hits(*near), Hits(*opaque)


def cast_small(prims: Primitives, origin: np.ndarray, dirs: np.ndarray,
               transparent_visible: bool = True) -> tuple[Hits, Hits]:
    """Like :func:`cast` for a few rays (a LiDAR scan): all primitives at once by broadcasting."""
    o = np.asarray(origin, np.float32)
    d = np.asarray(dirs, np.float32).reshape(-1, 3)
    n = len(d)
    t_all = [_plane_t(o, d, 0.0)[:, None], _plane_t(o, d, prims.ceiling_height)[:, None]]
    if prims.num_boxes:
        safe = np.where(np.abs(d) < 1e-12, np.float32(1e-12), d)
        invd = tuple((1.0 / safe[:, k])[:, None] for k in range(3))
        t_all.append(_box_t(o, invd, prims.box_min.T[:, None, :], prims.box_max.T[:, None, :]))
    if len(prims.cyl):
        c = prims.cyl.T[:, None, :]  # (5, 1, Nc)
        t_all.append(_cyl_t(o, d[:, None, :], c))
    t = np.concatenate(t_all, 1).astype(np.float32)  # (n, num_objects)
    transparent = np.concatenate([[False, False], TABLE.transparent[prims.box_material],
                                  TABLE.transparent[prims.cyl_material]])
    t_op = np.where(transparent[None, :], np.inf, t)
    if not transparent_visible:
        t = t_op

    def nearest(tt: np.ndarray) -> Hits:
        k = tt.argmin(1)
        best = tt[np.arange(n), k]
        return Hits(best, np.where(np.isfinite(best), k, -1).astype(np.int32))

    return nearest(t), nearest(t_op)


def surface_normals(prims: Primitives, points: np.ndarray, dirs: np.ndarray,
                    obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World normals (facing the ray) and surface (u, v) coordinates in metres at hit points.

    Works on flat index sets per primitive kind with per-axis arrays (no small-axis
    reductions), since this runs on every pixel of every frame.
    """
    shape = obj.shape
    obj = obj.reshape(-1)
    pts = points.reshape(-1, 3)
    nx, ny, nz = (np.zeros(obj.shape, np.float32) for _ in range(3))
    u, v = np.zeros(obj.shape, np.float32), np.zeros(obj.shape, np.float32)
    planes = np.flatnonzero((obj == FLOOR_ID) | (obj == CEILING_ID))
    nz[planes] = 1.0
    u[planes], v[planes] = pts[planes, 0], pts[planes, 1]
    nb = prims.num_boxes
    box = np.flatnonzero((obj >= 2) & (obj < 2 + nb))
    if box.size:
        bi = obj[box] - 2
        p = pts[box]
        d = [np.minimum(np.abs(p[:, k] - prims.box_min[bi, k]),
                        np.abs(p[:, k] - prims.box_max[bi, k])) for k in range(3)]
        ax0 = (d[0] <= d[1]) & (d[0] <= d[2])
        ax1 = ~ax0 & (d[1] <= d[2])
        ax2 = ~ax0 & ~ax1
        nx[box[ax0]], ny[box[ax1]], nz[box[ax2]] = 1.0, 1.0, 1.0
        u[box] = np.where(ax0, p[:, 1], p[:, 0])
        v[box] = np.where(ax2, p[:, 1], p[:, 2])
    cyl = np.flatnonzero(obj >= 2 + nb)
    if cyl.size:
        c = prims.cyl[obj[cyl] - 2 - nb]
        p = pts[cyl]
        rx, ry = p[:, 0] - c[:, 0], p[:, 1] - c[:, 1]
        rr = np.sqrt(rx * rx + ry * ry)
        side = rr >= c[:, 2] * 0.999
        inv = 1.0 / np.maximum(rr, 1e-9)
        nx[cyl] = np.where(side, rx * inv, 0)
        ny[cyl] = np.where(side, ry * inv, 0)
        nz[cyl] = np.where(side, 0, 1)
        u[cyl] = np.arctan2(ry, rx) * c[:, 2]
        v[cyl] = p[:, 2]
    dv = dirs.reshape(-1, 3)
    sign = np.where(nx * dv[:, 0] + ny * dv[:, 1] + nz * dv[:, 2] > 0, -1.0, 1.0)
    n = np.stack([nx * sign, ny * sign, nz * sign], -1).astype(np.float32)
    return n.reshape(*shape, 3), np.stack([u, v], -1).reshape(*shape, 2)
