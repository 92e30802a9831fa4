"""The synthetic world: reproducibility, physical truths of the sensors, maps and movers."""

from __future__ import annotations

import numpy as np
import pytest

from distill.config import compose
from distill.core.classes import GLASS, PERSON
from distill.data.occupancy_map import OCCUPIED
from distill.data.synthetic.occupancy import static_map
from distill.data.synthetic.rig import RigConfig
from distill.data.synthetic.world import SyntheticWorld, world_config
from distill.data.true_occupancy import Grid, true_grid


def small_world(scene="corridor", seed=0, seq=0, **overrides) -> SyntheticWorld:
    ov = [f"scene={scene}", "out=unused", "rig.width=64", "rig.height=48",
          *[f"{k}={v}" for k, v in overrides.items()]]
    return SyntheticWorld(world_config(compose("synth", ov)), seed=seed, seq_index=seq)


def test_frames_are_pure_functions_of_seed_and_index():
    a, b = small_world(seed=3), small_world(seed=3)
    fa, fb = a.frame(17), b.frame(17)
    for k in ("rgb", "gt", "teacher", "seg", "scan"):
        assert np.array_equal(getattr(fa, k), getattr(fb, k)), k
    assert np.array_equal(fa.tof.depth, fb.tof.depth)
    a.frame(3)  # rendering another frame first changes nothing
    assert np.array_equal(a.frame(17).tof.depth, fa.tof.depth)
    other = small_world(seed=4).frame(17)
    assert not np.array_equal(other.rgb, fa.rgb)


def test_truth_depth_matches_geometry_in_the_nav_corridor():
    w = small_world("nav_corridor", **{"trajectory.sway": 0.0, "trajectory.yaw_jitter": 0.0,
                                        "trajectory.start_fraction": 0.0})
    fr = w.frame(0)
    x, y, yaw = fr.pose
    assert (x, y, yaw) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    # the centre pixel looks down the corridor and is pitched 5 deg down onto the floor
    cam_h, pitch = RigConfig.camera_height, np.radians(RigConfig.camera_pitch_deg)
    h, wd = fr.gt.shape
    v = (h - 1) / 2
    assert fr.seg[int(v), wd // 2] == 0  # floor
    expected_range = cam_h / np.sin(pitch)
    centre = fr.gt[h // 2 - 1:h // 2 + 1, wd // 2 - 1:wd // 2 + 1].mean()
    assert centre == pytest.approx(expected_range, rel=0.08)


def test_glass_is_truth_for_camera_and_transparent_to_lidar():
    w = small_world("glass_corridor", seed=1)
    fr = w.frame(40)
    glass = fr.seg == GLASS
    assert glass.mean() > 0.1
    # truth at glass is the glass surface, the opaque surface behind is farther
    behind = fr.view.behind.depth[glass]
    assert (behind >= fr.gt[glass] - 1e-4).all() and (behind > fr.gt[glass] + 0.05).mean() > 0.5
    assert (fr.scan_class != GLASS).all()  # the LiDAR never returns from glass
    # away from pane edges (mixed pixels), the ToF never reports the glass surface itself
    import cv2

    inner = cv2.erode(glass.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    tof = fr.tof.depth[inner]
    near_glass = np.abs(tof - fr.gt[inner]) < 0.02
    assert inner.sum() > 100 and not (near_glass & (tof > 0)).any()


def test_lidar_sees_legs_of_people_only():
    w = small_world("lobby", seed=2)
    fr = w.frame(0)
    person = np.flatnonzero(fr.scan_class == PERSON)
    assert person.size
    # the person beams end on the surface of a leg cylinder (not a torso): project them
    T = rig_world_lidar(w, fr.pose)
    a = w.lidar.angles[person]
    pts = T[:2, 3] + fr.scan[person, None] * np.stack(
        [np.cos(a + fr.pose[2]), np.sin(a + fr.pose[2])], -1)
    legs = np.array([c for _, _, c in fr.moving if c[3] == 0.0])
    torsos = np.array([c for _, _, c in fr.moving if 0.5 < c[3] < 1.0])
    d_leg = np.hypot(pts[:, None, 0] - legs[None, :, 0], pts[:, None, 1] - legs[None, :, 1])
    dist = np.abs(d_leg - legs[None, :, 2]).min(1)
    assert (dist < 0.05).all()  # on a leg surface, within 5 sigma of range noise
    d_torso = np.hypot(pts[:, None, 0] - torsos[None, :, 0], pts[:, None, 1] - torsos[None, :, 1])
    assert (np.abs(d_torso - torsos[None, :, 2]).min(1) > 0.03).any()
    ranges = fr.scan[np.isfinite(fr.scan)]
    assert (ranges >= w.lidar.range_min).all() and (ranges <= w.lidar.range_max).all()


def rig_world_lidar(w, pose):
    from distill.data.synthetic import rig

    return rig.T_world_base(*pose) @ w.lidar.T_base_lidar


def test_static_map_and_true_grid_are_conservative():
    w = small_world("corridor")
    m = static_map(w.scene)
    assert (m.grid == OCCUPIED).mean() > 0.05
    # a 0.02 m glass pane must be occupied on any grid, even a coarse one
    glass_boxes = np.flatnonzero(w.scene.box_class == GLASS)
    lo, hi = w.scene.box_min[glass_boxes[0]], w.scene.box_max[glass_boxes[0]]
    cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    g = Grid((cx - 1.0, cy - 1.0), (20, 20), 0.1)
    occ = true_grid(m, None, g)
    assert occ[int((cy - g.origin[1]) / 0.1), int((cx - g.origin[0]) / 0.1)]
    # pedestrians appear on the grid at their position
    fr = w.frame(0)
    dyn = np.array([[o, c, *cyl] for o, c, cyl in fr.moving], np.float64)
    px, py = dyn[2, 2], dyn[2, 3]  # a torso
    g2 = Grid((px - 1.0, py - 1.0), (40, 40), 0.05)
    assert true_grid(m, dyn, g2)[20, 20] and not true_grid(m, None, g2)[20, 20]


def test_pedestrians_never_walk_through_the_robot():
    w = small_world("lobby", seed=3)
    for i in range(0, 600, 7):
        fr = w.frame(i)
        x, y, _ = fr.pose
        centres = np.array([c[:2] for _, _, c in fr.moving])
        assert (np.hypot(centres[:, 0] - x, centres[:, 1] - y) >= 0.6 - 0.25).all()
        assert fr.gt[fr.gt > 0].min() > 0.2  # never a camera inside a person


def test_the_static_map_lies_on_the_costmap_lattice_so_resampling_widens_nothing():
    """Bounds off the 5 cm lattice (a hazard corridor 1.63 m wide): a wall whose face is at
    y = 0.815 m fills the lattice cells it overlaps (rows [0.80, 0.85) on) and none before
    it; a map on the bounds' own offset would have widened it by a cell on the window."""
    from distill.data.synthetic.hazard_route import HazardRouteConfig, hazard_route

    scene = hazard_route(HazardRouteConfig(layout_seed=0, width=1.63, stations=1,
                                           kinds=("glass_pane",), pedestrians=0),
                         np.random.default_rng(0))
    assert abs(scene.bounds[1] / 0.05 - round(scene.bounds[1] / 0.05)) > 0.1  # off lattice
    m = static_map(scene)
    assert np.allclose(np.array(m.origin[:2]) / 0.05, np.round(np.array(m.origin[:2]) / 0.05))
    g = Grid((1.0, 0.60), (8, 4), 0.05)          # x 1.0-1.2 (no station), y 0.60-1.00
    column = true_grid(m, None, g)[:, 0]
    # rows: 0.60, 0.65, 0.70, 0.75 free; 0.80 (face at 0.815), 0.85, 0.90 (to 0.935) wall
    assert column.tolist() == [False, False, False, False, True, True, True, False]
