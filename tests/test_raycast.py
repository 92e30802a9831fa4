"""Ray caster: analytic distances, glass buffers, culling and the small-ray path agree."""

from __future__ import annotations

import numpy as np
import pytest

from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.raycast import Primitives, cast, cast_small, surface_normals

WALL, GLASS = TABLE.id("wall_paint_white"), TABLE.id("glass_clear")


def prims(boxes=(), cyls=()) -> Primitives:
    b = np.array([x[0] for x in boxes] or np.zeros((0, 3)), np.float32).reshape(-1, 3)
    B = np.array([x[1] for x in boxes] or np.zeros((0, 3)), np.float32).reshape(-1, 3)
    return Primitives(b, B, np.array([x[2] for x in boxes], np.int16),
                      np.array([1] * len(boxes), np.uint8),
                      np.array([c[0] for c in cyls] or np.zeros((0, 5)), np.float32).reshape(-1, 5),
                      np.array([c[1] for c in cyls], np.int16), np.array([2] * len(cyls), np.uint8),
                      TABLE.id("floor_tile_matte"), 0, 3.0, TABLE.id("ceiling"), 5)


def test_box_cylinder_and_planes_at_analytic_distances():
    p = prims(boxes=[((2.0, -1, 0), (2.1, 1, 3), WALL)], cyls=[((1.0, 0.5, 0.2, 0, 1.8), WALL)])
    o = np.array([0, 0, 1.0], np.float32)
    d = np.array([[1, 0, 0], [1, 0.5, 0], [0, 0, -1], [0, 0, 1]], np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    near, _ = cast(p, o, d)
    # +x hits the wall at x=2; towards the cylinder centre (1, 0.5): |c| - r
    assert near.t[0] == pytest.approx(2.0, abs=1e-5) and near.obj[0] == 2
    assert near.t[1] == pytest.approx(np.hypot(1, 0.5) - 0.2, abs=1e-5) and near.obj[1] == 3
    assert near.t[2] == pytest.approx(1.0) and near.obj[2] == 0  # floor
    assert near.t[3] == pytest.approx(2.0) and near.obj[3] == 1  # ceiling


def test_glass_is_seen_first_and_skipped_by_the_opaque_buffer():
    p = prims(boxes=[((1.0, -1, 0), (1.02, 1, 3), GLASS), ((3.0, -1, 0), (3.1, 1, 3), WALL)])
    o = np.array([0, 0, 1.0], np.float32)
    d = np.array([[1, 0, 0]], np.float32)
    near, opaque = cast(p, o, d)
    assert near.obj[0] == 2 and near.t[0] == pytest.approx(1.0)
    assert opaque.obj[0] == 3 and opaque.t[0] == pytest.approx(3.0)
    near2, _ = cast(p, o, d, transparent_visible=False)
    assert near2.obj[0] == 3


def test_cast_small_matches_cast():
    rng = np.random.default_rng(0)
    boxes = [(tuple(c - s), tuple(c + s), int(rng.integers(0, len(TABLE.materials))))
             for c, s in zip(rng.uniform(-4, 4, (20, 3)) + [0, 0, 1.5],
                             rng.uniform(0.05, 0.5, (20, 3)), strict=True)]
    cyls = [((*rng.uniform(-4, 4, 2), rng.uniform(0.05, 0.3), 0.0, rng.uniform(0.3, 2)), WALL)
            for _ in range(10)]
    p = prims(boxes, cyls)
    d = rng.normal(size=(200, 3)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.array([0.1, 0.2, 1.0], np.float32)
    a_near, a_op = cast(p, o, d)
    b_near, b_op = cast_small(p, o, d)
    assert np.array_equal(a_near.obj, b_near.obj) and np.array_equal(a_op.obj, b_op.obj)
    assert np.allclose(a_near.t, b_near.t)


def test_normals_face_the_ray():
    p = prims(boxes=[((2.0, -1, 0), (2.1, 1, 3), WALL)], cyls=[((0, 2, 0.3, 0, 2), WALL)])
    o = np.array([0, 0, 1.0], np.float32)
    d = np.array([[1, 0, 0], [0, 1, 0]], np.float32)
    near, _ = cast(p, o, d)
    pts = o + near.t[:, None] * d
    n, uv = surface_normals(p, pts, d, near.obj)
    assert np.allclose(n[0], [-1, 0, 0]) and np.allclose(n[1], [0, -1, 0], atol=1e-5)
    assert uv.shape == (2, 2)


def test_screen_space_culling_changes_nothing():
    """Rendering with per-primitive pixel rectangles equals testing every ray."""
    from distill.config import compose
    from distill.data.synthetic import rig
    from distill.data.synthetic.view import screen_rects
    from distill.data.synthetic.world import SyntheticWorld, world_config

    w = SyntheticWorld(world_config(compose("synth", ["out=x", "scene=corridor", "rig.width=64",
                                                       "rig.height=48"])), seed=5)
    for i in (0, 40, 80):
        T = rig.T_world_base(*w.pose(i)) @ w.T_base_camera
        prims = w.scene.primitives(i / 30)
        dirs = (w._rays @ T[:3, :3].T.astype(np.float32)).astype(np.float32)
        o = T[:3, 3].astype(np.float32)
        rects = screen_rects(prims, w.camera, np.linalg.inv(T))
        assert any(r is not None and r[1] - r[0] < 48 for r in rects)  # culling does cull
        culled = cast(p := prims, o, dirs, rects)
        full = cast(p, o, dirs)
        for a, b in zip(culled, full, strict=True):
            assert np.array_equal(a.obj, b.obj) and np.array_equal(a.t, b.t)
