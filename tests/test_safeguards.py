"""Safeguards on learned depth, one by one, on frames whose errors are known."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from distill.config import compose
from distill.core.classes import FLOOR, GLASS, PERSON, WALL
from distill.data.synthetic.world import SyntheticWorld, world_config
from distill.runtime.backend import Inference
from distill.runtime.backproject import BackProjector
from distill.runtime.costmap import LETHAL
from distill.runtime.pipeline import FusionPipeline, PipelineConfig, RuntimeFrame
from distill.runtime.safeguards import (
    GroundRays,
    MarkPersistence,
    SafeguardConfig,
    edge_pixels,
    glass_contact_depth,
)


class Scripted:
    """A metric 'model' that returns the true depth with a scripted error per frame."""

    kind = "metric_depth"

    def __init__(self):
        self.depth = None
        self.labels = None
        self.log_b = None

    def infer(self, rgb):
        return Inference(self.depth, "metric_depth", self.labels, 1e-4, self.log_b)


@pytest.fixture(scope="module")
def world():
    cfg = compose("synth", ["scene=nav_corridor", "out=x", "rig.width=128", "rig.height=96",
                            "scene.pillars=[[3.0,1,0.45,0.4]]"])
    return SyntheticWorld(world_config(cfg), seed=3)


def _frame(world, f, t):
    return RuntimeFrame(t, f.pose, world.camera.K, world.T_base_camera, rgb=f.rgb,
                        tof=f.tof.depth, conf=f.tof.conf)


OFF = vars(SafeguardConfig.off())


def _pipe(backend, **guards):
    """Learned depth alone builds the costmap (the closed loop's runtime=source; the ToF still
    calibrates the scale), with only the safeguards named here."""
    cfg = PipelineConfig(use_lidar=False, use_tof=False, use_learned=True,
                         safeguards=SafeguardConfig(**{**OFF, **guards}))
    return FusionPipeline(cfg, backend)


def _truth_cells(world, res, pipe):
    from distill.data.synthetic.occupancy import static_map
    from distill.data.true_occupancy import Grid, true_grid

    g = Grid(res.costmap_origin, res.costmap.shape, pipe.cfg.costmap.resolution)
    return true_grid(static_map(world.scene, band=world.cfg.band), None, g)


def _near_truth(t):
    import cv2

    return cv2.dilate(t.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0


def test_a_floor_lifted_by_a_known_depth_error_is_dropped(world):
    """Floor pixels 20 % short rise 7 cm: above the 5 cm band, false obstacles everywhere on
    the floor; the floor-plane test (r = 0.3) drops them and keeps the walls."""
    f = world.frame(40)
    be = Scripted()
    be.depth = np.where(f.seg == FLOOR, 0.8 * f.gt, f.gt).astype(np.float32)
    plain, guarded = _pipe(be), _pipe(be, floor_margin=0.3)
    r0 = plain.step(_frame(world, f, 0.0))
    r1 = guarded.step(_frame(world, f, 0.0))
    near = _near_truth(_truth_cells(world, r0, plain))
    false0 = ((r0.costmap == LETHAL) & ~near).sum()
    false1 = ((r1.costmap == LETHAL) & ~near).sum()
    assert false0 > 50 and false1 == 0
    assert (r1.costmap == LETHAL).sum() > 30          # walls and the pillar still mark
    assert r1.counts["guard_floor_margin"] > 0
    # the same floor through the segmentation: its floor pixels are dropped by label
    be.labels = f.seg
    r2 = _pipe(be, floor_labels=True).step(_frame(world, f, 0.0))
    assert ((r2.costmap == LETHAL) & ~near).sum() == 0 and r2.counts["guard_floor_labels"] > 0
    be.labels = None                                   # no labels: counted, nothing dropped
    r3 = _pipe(be, floor_labels=True).step(_frame(world, f, 0.0))
    assert r3.counts["guard_no_labels"] == 1
    assert ((r3.costmap == LETHAL) & ~near).sum() == false0


def test_a_lone_learned_mark_does_not_persist_and_a_real_one_marks_k_updates_late(world):
    """A phantom obstacle in one frame marks without persistence and never with [3, 5];
    the pillar, seen by learned depth alone, marks on the 3rd update."""
    frames = [world.frame(40 + i) for i in range(6)]
    phantom_at = 2

    def depth(i, f):
        d = f.gt.copy()
        if i == phantom_at:   # a 1 m wall across the middle of the view, in free space
            h, w = d.shape
            d[h // 3:h // 2, w // 3:2 * w // 3] = 1.0
        return d

    be = Scripted()
    plain, guarded = _pipe(be), _pipe(be, persistence=[3, 5])
    lethal0, lethal1 = [], []
    for i, f in enumerate(frames):
        be.depth = depth(i, f)
        r0 = plain.step(_frame(world, f, 0.1 * i))
        r1 = guarded.step(_frame(world, f, 0.1 * i))
        near = _near_truth(_truth_cells(world, r0, plain))
        lethal0.append(((r0.costmap == LETHAL) & ~near).sum())
        lethal1.append((r1.costmap == LETHAL).sum())
        if i == phantom_at:
            phantom_false = ((r1.costmap == LETHAL) & ~near).sum()
    assert lethal0[phantom_at] > 5 and phantom_false == 0
    assert lethal1[0] == lethal1[1] == 0          # k - 1 = 2 updates of latency
    assert lethal1[2] > 20 and lethal1[5] >= lethal1[2]
    assert r1.counts["guard_pending"] > 0


def test_tof_flying_pixels_leave_the_cloud_and_learned_depth_is_untouched(world):
    """A ToF pixel between a near and a far surface (a flying pixel) leaves the obstacle
    cloud with tof_edge_ratio; learned pixels are not tested by it."""
    f = world.frame(40)
    tof = f.tof.depth.copy()
    conf = np.ones_like(f.tof.conf)
    h, w = tof.shape
    tof[:, :] = 2.0
    tof[:, w // 2:] = 4.0
    tof[:, w // 2] = 3.0                          # the mixed column
    cfg = PipelineConfig(use_lidar=False, use_tof=True, use_learned=False)
    rs = {}
    for name, ratio in (("plain", None), ("guarded", 1.15)):
        pipe = FusionPipeline(replace(cfg, safeguards=SafeguardConfig(
            **{**OFF, "tof_edge_ratio": ratio})))
        rs[name] = pipe.step(RuntimeFrame(0.0, f.pose, world.camera.K, world.T_base_camera,
                                          rgb=f.rgb, tof=tof, conf=conf))
    assert rs["guarded"].counts["guard_tof_edges"] >= 2 * h
    assert len(rs["guarded"].cloud) < len(rs["plain"].cloud)
    with pytest.raises(ValueError, match="tof_edge_ratio"):
        SafeguardConfig(tof_edge_ratio=0.9)


def test_glass_takes_the_depth_of_its_floor_line_where_the_line_is_seen():
    """Column 0: a pane on a sill above the floor (contact found); column 1: a person hides
    the pane's foot; column 2: the pane runs out of the image; column 3: no glass. The
    pane's pixels get depths that put them all at the floor line's horizontal range."""
    h, w = 12, 4
    lab = np.full((h, w), FLOOR, np.uint8)
    lab[:6, :3] = GLASS
    lab[6, 0] = WALL                       # the sill
    lab[6, 1] = PERSON
    lab[6:, 2] = GLASS
    lab[:, 3] = WALL
    K = np.array([[10.0, 0, 2], [0, 10.0, 2], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]   # optical z forward = base x
    T[2, 3] = 0.35
    proj = BackProjector(K, (h, w), T)
    ground = GroundRays(proj.dirs, proj.origin, (h, w))
    depth, mask = glass_contact_depth(lab, ground, np.ones((h, w), bool))
    assert mask[:6, 0].all() and not mask[:, 1:].any() and not mask[6:, 0].any()
    pts = proj.origin + depth[:6, 0, None] * proj.dirs.reshape(h, w, 3)[:6, 0]
    reach = np.hypot(pts[:, 0] - proj.origin[0], pts[:, 1] - proj.origin[1])
    # the floor line between rows 6 and 7: the ray of (u, v) = (0, 6.5) meets z = 0 at
    # optical depth 0.35 / 0.45, with a lateral offset of (0 - 2) / 10 per metre of depth
    expect = 0.35 / ((6.5 - 2) / 10.0) * np.hypot(1.0, (0 - 2) / 10.0)
    assert np.allclose(reach, expect, rtol=1e-4)
    blocked = np.ones((h, w), bool)
    blocked[:3, 0] = False                 # e.g. the ToF has a valid return there
    _, mask2 = glass_contact_depth(lab, ground, blocked)
    assert not mask2[:3, 0].any() and mask2[3:6, 0].all()


def test_an_oblique_pane_seen_by_a_pitched_camera_is_put_on_its_plane():
    """A pane along the robot's left (base y = 0.8 m), seen obliquely by a camera pitched 5
    degrees down, labelled exactly. The plane fitted through the feet of the neighbouring
    columns puts its pixels on the pane; the plane facing the camera (glass_span=0) puts
    them about 3 % short, which on a 5 cm grid moves the pane a cell towards the robot."""
    import math

    h, w = 60, 80
    K = np.array([[40.0, 0, 39.5], [0, 40.0, 29.5], [0, 0, 1]])
    p = math.radians(5.0)
    level = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)   # optical z = base x
    pitch = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0],
                      [-math.sin(p), 0, math.cos(p)]])
    T = np.eye(4)
    T[:3, :3] = pitch @ level
    T[2, 3] = 0.35
    proj = BackProjector(K, (h, w), T)
    d = proj.dirs.reshape(h, w, 3).astype(np.float64)
    o = proj.origin.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_pane = np.where(d[..., 1] > 1e-9, (0.8 - o[1]) / d[..., 1], np.inf)
        t_floor = np.where(d[..., 2] < -1e-9, -o[2] / d[..., 2], np.inf)
    pane = np.isfinite(t_pane) & (t_pane < t_floor) & (o[2] + t_pane * d[..., 2] < 2.0)
    lab = np.full((h, w), WALL, np.uint8)
    lab[pane] = GLASS
    lab[~pane & np.isfinite(t_floor)] = FLOOR
    ground = GroundRays(proj.dirs, proj.origin, (h, w))
    err = {}
    for span in (0, 4):
        depth, mask = glass_contact_depth(lab, ground, np.ones((h, w), bool), 2.5, span)
        assert not (mask & ~pane).any()
        horizontal = depth * np.hypot(d[..., 0], d[..., 1])
        assert mask.sum() > 0.5 * (pane & (t_pane * np.hypot(d[..., 0], d[..., 1]) < 2.5)).sum()
        assert (horizontal[mask] < 2.5).all()
        err[span] = depth[mask] / t_pane[mask] - 1.0
    assert abs(np.median(err[4])) < 0.005 and np.percentile(np.abs(err[4]), 95) < 0.03
    assert np.median(err[0]) < -0.015
    with pytest.raises(ValueError, match="glass_span"):
        SafeguardConfig(glass_span=-1)


def test_glass_seen_through_is_put_back_on_its_pane():
    """A model that puts every glass pixel at 1.8x its depth (the surface behind the pane):
    with glass_contact the fused glass depth comes back to within a few per cent."""
    from distill.data.synthetic.world import SyntheticWorld, world_config

    cfg = compose("synth", ["scene=glass_corridor", "out=x", "rig.width=128",
                            "rig.height=96"])
    gw = SyntheticWorld(world_config(cfg), seed=3)
    f = gw.frame(10)
    be = Scripted()
    be.depth = np.where(f.seg == GLASS, 1.8 * f.gt, f.gt).astype(np.float32)
    be.labels = f.seg
    err = {}
    for on in (False, True):
        guards = SafeguardConfig(**{**OFF, "glass_contact": on})
        pipe = FusionPipeline(PipelineConfig(use_lidar=False, use_tof=True, use_learned=True,
                                             safeguards=guards), be)
        r = pipe.step(RuntimeFrame(0.0, f.pose, gw.camera.K, gw.T_base_camera, rgb=f.rgb,
                                   tof=f.tof.depth, conf=f.tof.conf))
        k = r.grid_stride          # the fused image is on the working grid
        glass = (f.seg == GLASS)[::k, ::k] & (r.source == 2) & (f.gt[::k, ::k] > 0)
        assert glass.sum() > 100
        err[on] = np.median(np.abs(r.fused[glass] / f.gt[::k, ::k][glass] - 1))
        if on:
            assert r.counts["guard_glass_contact"] > 100
    assert err[False] > 0.5 and err[True] < 0.1
    be.labels = None                       # no segmentation: the rule is skipped, counted
    pipe = FusionPipeline(PipelineConfig(use_lidar=False, use_tof=True, use_learned=True,
                                         safeguards=SafeguardConfig(**{**OFF,
                                                                       "glass_contact": True})),
                          be)
    r = pipe.step(RuntimeFrame(0.0, f.pose, gw.camera.K, gw.T_base_camera, rgb=f.rgb,
                               tof=f.tof.depth, conf=f.tof.conf))
    assert r.counts["guard_glass_no_labels"] == 1 and "guard_glass_contact" not in r.counts


def test_the_uncertainty_gate_drops_what_the_model_doubts(world):
    """A phantom wall in free space that the model's head marks as doubtful (expected error
    0.5 m at 1 m) is dropped at uncertainty_ratio 0.2; the walls it is sure of (2 cm) stay;
    a model without the head is counted and nothing is dropped."""
    f = world.frame(40)
    be = Scripted()
    d = f.gt.copy()
    h, w = d.shape
    band = (slice(h // 3, h // 2), slice(w // 3, 2 * w // 3))
    d[band] = 1.0
    be.depth = d.astype(np.float32)
    log_b = np.full(d.shape, np.log(0.02), np.float32)
    log_b[band] = np.log(0.5)
    plain = _pipe(be).step(_frame(world, f, 0.0))
    be.log_b = log_b
    gated = _pipe(be, uncertainty_ratio=0.2).step(_frame(world, f, 0.0))
    near = _near_truth(_truth_cells(world, plain, _pipe(be)))
    assert ((plain.costmap == LETHAL) & ~near).sum() > 5
    assert ((gated.costmap == LETHAL) & ~near).sum() == 0
    assert (gated.costmap == LETHAL).sum() > 30 and gated.counts["guard_uncertain"] > 0
    be.log_b = None
    blind = _pipe(be, uncertainty_ratio=0.2).step(_frame(world, f, 0.0))
    assert blind.counts["guard_no_uncertainty"] == 1
    assert (blind.costmap == LETHAL).sum() == (plain.costmap == LETHAL).sum()
    with pytest.raises(ValueError, match="uncertainty_ratio"):
        SafeguardConfig(uncertainty_ratio=0.0)


def test_edge_pixels_and_the_history_follow_the_window():
    d = np.full((6, 8), 2.0, np.float32)
    d[:, 4:] = 4.0
    edge = edge_pixels(d, 1.2)
    assert edge[:, 3:5].all() and not edge[:, :3].any() and not edge[:, 5:].any()
    wide = edge_pixels(d, 1.2, window=5)           # two pixels either side of the step
    assert wide[:, 2:6].all() and not wide[:, :2].any() and not wide[:, 6:].any()
    with pytest.raises(ValueError, match="edge_window"):
        SafeguardConfig(edge_window=4)
    d[0, 0] = 0.0                                  # no depth is not an edge by itself
    assert not edge_pixels(d, 1.2)[1, 1]
    hist = MarkPersistence(2, 3, (4, 4))
    rows, cols = np.array([1]), np.array([1])
    inside = np.array([True])
    assert not hist.filter((0, 0), rows, cols, inside)[0]
    # the window moved one cell in +x: the same world cell is now column 0
    assert hist.filter((1, 0), rows, cols - 1, inside)[0]
    assert hist.filter((1, 0), rows, cols, inside)[0]   # a neighbour's hits support it
    assert not hist.filter((1, 0), rows + 2, cols + 2, inside)[0]   # a new cell starts empty
    with pytest.raises(ValueError, match="persistence"):
        SafeguardConfig(persistence=[4, 3])
    with pytest.raises(ValueError, match="floor_margin"):
        SafeguardConfig(floor_margin=1.5)


def test_the_calibration_policy_of_a_metric_model():
    """median applies the ToF's scale; bounded clamps it to 1 +- max_correction; none keeps
    the model's own metres (and works without any ToF); a relative model always gets eq. 1."""
    from distill.runtime.calibrate import CalibrationConfig, ScaleCalibrator

    tof = np.full((20, 20), 2.0, np.float32)
    pred = np.full((20, 20), 2.5, np.float32)    # the model says 2.5 m, the ToF 2.0 m
    valid = np.ones((20, 20), bool)
    scales = {}
    for policy in ("median", "bounded", "none"):
        cal = ScaleCalibrator(CalibrationConfig(metric_policy=policy, max_correction=0.1))
        scales[policy] = cal.update(tof, pred, valid, 0.0)
    assert scales["median"].scale == pytest.approx(0.8)
    assert scales["bounded"].scale == pytest.approx(0.9)
    assert scales["none"].scale == 1.0 and scales["none"].raw_scale == pytest.approx(0.8)
    assert scales["none"].health == "trusted"
    blind = ScaleCalibrator(CalibrationConfig(metric_policy="none"))
    assert blind.update(tof * 0, pred, valid & False, 0.0).scale == 1.0
    rel = ScaleCalibrator(CalibrationConfig(kind="relative_depth", metric_policy="none"))
    assert rel.update(tof, pred, valid, 0.0).scale == pytest.approx(0.8)
    with pytest.raises(ValueError, match="metric_policy"):
        CalibrationConfig(metric_policy="trust")


@pytest.mark.parametrize("group, cls_path", [
    ("safeguards", "distill.runtime.safeguards:SafeguardConfig"),
    ("calibration", "distill.runtime.calibrate:CalibrationConfig"),
])
def test_yaml_defaults_equal_the_dataclass(group, cls_path):
    """conf/<group>/default.yaml lists every field with the dataclass's default; run and sim
    compose it."""
    import dataclasses
    import importlib

    from distill.config import to_dataclass

    mod, name = cls_path.split(":")
    cls = getattr(importlib.import_module(mod), name)
    for command in ("run", "sim"):
        section = compose(command)[group]
        assert set(section.keys()) == {f.name for f in dataclasses.fields(cls)}, command
        assert to_dataclass(cls, section, group) == cls()
    # one key overrides from the command line
    key, value = ("floor_margin", 0.2) if group == "safeguards" else ("metric_policy", "none")
    assert compose("sim", [f"{group}.{key}={value}"])[group][key] == value
    if group == "safeguards":   # safeguards=off: the paper's pipeline, every switch off
        assert to_dataclass(cls, compose("run", ["safeguards=off"]).safeguards, group) == \
            cls(**OFF)


def test_the_floor_margin_follows_the_learned_floor_error_the_tof_measures():
    from distill.runtime.safeguards import FloorMargin, SafeguardConfig

    cfg = SafeguardConfig(floor_from_tof=True, floor_tof_k=2.0, floor_margin_min=0.05,
                          floor_tof_hold_s=1.0)
    fm = FloorMargin(cfg)
    h, w = 20, 30
    tof = np.full((h, w), 2.0, np.float32)
    heights = np.zeros((h, w), np.float32)            # every ToF point on the floor
    valid = np.ones((h, w), bool)
    rng = np.random.default_rng(0)
    err = rng.uniform(-0.05, 0.05, (h, w)).astype(np.float32)
    m = fm.update(tof * (1 + err), tof, valid, heights, 0.0)
    assert m == pytest.approx(2 * np.quantile(np.abs(err), 0.9), rel=1e-3)   # about 0.09
    lo, hi = pytest.approx(cfg.floor_margin_min), pytest.approx(cfg.floor_margin)
    assert fm.update(tof, tof, valid, heights, 0.1) == lo        # an exact floor: the least
    assert fm.update(tof * 2, tof, valid, heights, 0.2) == hi    # capped at floor_margin
    # no ToF floor (a polished stretch, or points off the floor): the last margin holds,
    # then the fixed margin returns
    off_floor = heights + 0.5
    assert fm.update(tof, tof, valid, off_floor, 0.9) == hi
    fm.update(tof, tof, valid, heights, 1.0)
    assert fm.update(tof, tof, ~valid, heights, 1.5) == lo
    assert fm.update(tof, tof, ~valid, heights, 2.1) == hi
    with pytest.raises(ValueError, match="floor_margin_min"):
        SafeguardConfig(floor_margin_min=0.0)
