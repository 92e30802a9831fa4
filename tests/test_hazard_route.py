"""The hazard route: layouts from their own seed, hazards the LiDAR and the ToF miss, and
what the closed loop says a robot hit."""

from __future__ import annotations

import numpy as np
import pytest

from distill.config import compose
from distill.core.classes import FLOOR, GLASS, WALL
from distill.data.synthetic.hazard_route import HazardRouteConfig, hazard_route, station_kinds
from distill.sim.closed_loop import build_world
from distill.sim.collision import clearance, nearest_obstacle


def _layout(seed: int, world_seed: int = 0, **kw):
    return hazard_route(HazardRouteConfig(layout_seed=seed, **kw),
                        np.random.default_rng(world_seed))


def test_a_layout_comes_from_its_seed_and_the_episode_seed_only_times_the_people():
    a, b = _layout(3, world_seed=0), _layout(3, world_seed=9)
    np.testing.assert_array_equal(a.box_min, b.box_min)
    np.testing.assert_array_equal(a.cyl, b.cyl)
    assert a.pedestrians[0].start == b.pedestrians[0].start       # where they cross: layout
    assert a.pedestrians[0].phase != b.pedestrians[0].phase       # when: the episode
    c = _layout(4)
    assert a.box_min.shape != c.box_min.shape or not np.array_equal(a.box_min, c.box_min)


def test_every_layout_holds_glass_and_something_off_the_scan_plane():
    for seed in range(20):
        kinds = station_kinds(HazardRouteConfig(layout_seed=seed),
                              np.random.default_rng([seed, 4099]))
        assert set(kinds) & {"glass_pane", "glass_door"}, (seed, kinds)
        assert set(kinds) & {"low_box", "bench"}, (seed, kinds)
        assert (_layout(seed).box_class == GLASS).any()
    with pytest.raises(ValueError, match="unknown hazard kinds"):
        HazardRouteConfig(kinds=("glass_pane", "trampoline"))
    with pytest.raises(ValueError, match="do not fit"):
        HazardRouteConfig(stations=8)


def _one(kind: str, tmp_over=()):
    """A world with a single station of ``kind`` 2.5 m from the start, the robot 1.2 m
    before it in the free gap's line of sight (on the centre line), facing it."""
    cfg = compose("sim", ["scene=hazard_route", "scene.stations=1", f"scene.kinds=[{kind}]",
                          "scene.pedestrians=0", "scene.polished_fraction=0.0", *tmp_over])
    return build_world(cfg, 0)


@pytest.mark.parametrize("kind", ["glass_pane", "low_box", "bench"])
def test_the_lidar_misses_the_hazard_and_the_camera_sees_it(kind):
    world = _one(kind)
    scene = world.scene
    # the station's footprint, and the robot 1.2 m before it on the station's side
    solid = ~np.isin(scene.box_class, [FLOOR, WALL])
    lo, hi = scene.box_min[solid].min(0), scene.box_max[solid].max(0)
    y = float((lo[1] + hi[1]) / 2)
    pose = (float(lo[0]) - 1.2, y, 0.0)
    f = world.render(0, 0.0, pose)
    ahead = np.abs(world.lidar.angles) < np.radians(2)
    assert np.all(f.scan[ahead] > 1.5)             # passes through, over or under it
    # the camera's true depth has the hazard at about its distance from the camera
    cam_x = pose[0] + world.cfg.rig.camera_x
    hit = (f.gt > 0) & (np.abs(f.gt - (float(lo[0]) - cam_x)) < 0.15)
    assert hit.sum() > 20
    # and the robot standing in it has hit it, by name
    x_in = float((lo[0] + hi[0]) / 2)
    assert clearance(scene, 0.0, (x_in, y), 0.2) < 0
    expected = {"glass_pane": "glass", "low_box": "low obstacle", "bench": "board"}[kind]
    assert nearest_obstacle(scene, 0.0, (x_in, y, 0.0), 0.2)[1] == expected


def test_a_polished_stretch_is_floor_not_an_obstacle():
    cfg = HazardRouteConfig(layout_seed=1, polished_fraction=0.5)
    scene = hazard_route(cfg, np.random.default_rng(0))
    slab = scene.box_class == 0
    assert slab.sum() >= 2 and np.all(scene.box_max[slab, 2] < 0.01)
    # on a slab, away from the stations and walls: no collision
    x = float((scene.box_min[slab][0, 0] + scene.box_max[slab][0, 0]) / 2)
    assert nearest_obstacle(scene, 0.0, (x, 0.0, 0.0), 0.2)[1] != "floor"


def test_the_matrix_drives_layouts_and_names_what_the_robot_hit(tmp_path):
    # one clear pane in a 5 m route: the LiDAR alone hits the glass it cannot see, true depth
    # under L+D drives round it; L runs once whatever the sources; rows per layout
    from distill.sim.closed_loop import run_all

    cfg = compose("sim", ["scene=hazard_route", "scene.length=5.0", "scene.stations=1",
                          "scene.kinds=[glass_pane]", "scene.pedestrians=0", "scene.first_x=2.0",
                          "config=[L,L+D]", "sources=[gt]", "layouts=[0,1]", "seeds=1",
                          "episode.pose_noise=[0.0,0.0,0.0]", "episode.timeout_s=20",
                          "rig.width=128", "rig.height=96", "gif=false", f"out={tmp_path}"])
    res = run_all(cfg, progress=False)
    lidar, depth = res["summary"]["L / no learned depth"], res["summary"]["L+D / gt"]
    assert lidar["success"] == 0 and lidar["causes"] == {"collision: glass": 2}
    assert depth["success"] == 2 and depth["collisions"] == 0
    assert set(depth["by_layout"]) == {"0", "1"} and depth["by_layout"]["0"]["success"] == 1
    assert [(e["config"], e["layout"]) for e in res["episodes"]] == \
        [("L", 0), ("L", 1), ("L+D", 0), ("L+D", 1)]
    text = (tmp_path / "table.md").read_text()
    assert "| L | no learned depth | 0/2 |" in text and "collision: glass 2" in text
    assert "layout 0 | layout 1" in text
    with pytest.raises(ValueError, match="has no layouts"):
        run_all(compose("sim", ["layouts=[0]", f"out={tmp_path}/x"]), progress=False)


def _walls_y(scene):
    """The inner faces of the two long walls (the boxes spanning most of the length)."""
    long = (scene.box_max[:, 0] - scene.box_min[:, 0]) > 3.0
    long &= scene.box_class == WALL
    left = long & (scene.box_min[:, 1] > 0)
    right = long & (scene.box_max[:, 1] < 0)
    return float(scene.box_max[right, 1].max()), float(scene.box_min[left, 1].min())


def test_each_layout_draws_its_width_off_the_lattice_and_keeps_its_stations():
    widths = [HazardRouteConfig(layout_seed=s).layout_width(None) for s in range(40)]
    assert all(1.55 <= w <= 1.7 for w in widths) and np.std(widths) > 0.02
    # half-widths land anywhere within a 5 cm cell, not on its edges only
    assert len({int((w / 2 / 0.05 % 1) * 4) for w in widths}) == 4
    # the width has its own stream: the kinds and the stations' x do not move with it
    a, b = _layout(5), _layout(5, width=1.6)
    free_a = a.box_class != WALL
    free_b = b.box_class != WALL
    # (a door's leaf is as long as the station is deep, so its slabs move a little)
    np.testing.assert_allclose(a.box_min[free_a, 0], b.box_min[free_b, 0], atol=0.05)
    lo, hi = _walls_y(b)
    assert (lo, hi) == pytest.approx((-0.8, 0.8))
    lo, hi = _walls_y(a)
    assert hi - lo == pytest.approx(HazardRouteConfig(layout_seed=5).layout_width(None))
    with pytest.raises(ValueError, match="scene.width"):
        HazardRouteConfig(width=(1.7, 1.5))
    with pytest.raises(ValueError, match="scene.gap"):
        HazardRouteConfig(width=(0.9, 1.7))
