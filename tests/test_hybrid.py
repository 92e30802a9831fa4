"""Hybrid targets: ToF validity (eq. 2), teacher alignment (eq. 1 / disparity fit), eq. 3."""

from __future__ import annotations

import numpy as np
import pytest

from distill.data.framestore import Frame, FrameRef
from distill.data.hybrid import (
    SOURCE_NONE,
    SOURCE_TEACHER,
    SOURCE_TOF,
    AlignResult,
    HybridConfig,
    align_teacher,
    build_target,
    hybrid_target,
    tof_valid_mask,
)


def _ramp(h: int = 12, w: int = 16, lo: float = 0.5, hi: float = 2.0) -> np.ndarray:
    return np.linspace(lo, hi, h * w).reshape(h, w)


# --------------------------------------------------------------------------- eq. 2


def test_tof_valid_mask_boundaries():
    tof = np.array([1.0, 1.0, 1.0, 0.05, 5.0, 0.051, 4.99, np.nan, np.inf, -1.0, 0.0],
                   np.float32)
    conf = np.array([0.5, 0.49, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0], np.float32)
    got = tof_valid_mask(tof, conf, tau=0.5, d_min=0.05, d_max=5.0)
    # conf == tau is valid; the range is open at both ends; NaN, inf, <= 0 are invalid
    assert got.tolist() == [True, False, True, False, False, True, True, False, False, False,
                            False]
    # a tau that is not exact in binary still has conf == tau valid (compared in float32)
    c = np.array([0.3, np.nextafter(np.float32(0.3), np.float32(0))], np.float32)
    assert tof_valid_mask(np.ones(2, np.float32), c, 0.3, 0.05, 5.0).tolist() == [True, False]
    # NaN confidence is invalid, no confidence means the range check alone
    assert not tof_valid_mask(np.ones(1), np.array([np.nan]), 0.5, 0.05, 5.0)[0]
    assert tof_valid_mask(tof, None, 0.5, 0.05, 5.0)[:3].tolist() == [True, True, True]


# --------------------------------------------------------------------------- alignment


def test_relative_depth_median_scale():
    raw = np.array([[1.0, 2.0, 1.0, 4.0, 2.0]])
    ref = np.array([[1.0, 4.0, 3.0, 400.0, 10.0]])  # ratios 1, 2, 3, 100, 5 -> median 3
    al = align_teacher(raw, "relative_depth", ref, np.ones_like(raw, bool),
                       cfg=HybridConfig(min_valid_fraction=0.0))
    assert al.ok and al.rule == "median" and al.scale == 3.0 and al.shift == 0.0
    assert al.metric.dtype == np.float32
    np.testing.assert_allclose(al.metric, 3.0 * raw)
    assert al.n_valid == 5 and al.valid_fraction == 1.0


def test_relative_depth_known_scale_and_eps():
    raw = _ramp()
    ref = 2.5 * raw
    raw[0, :4] = 0.0005  # <= eps: excluded from the median and invalid in the output
    ref[0, :4] = 100.0   # would drag the median if counted
    ref[1, :6] = 0.0     # no reference: excluded
    mask = np.ones(raw.shape, bool)
    mask[2, :] = False
    al = align_teacher(raw, "relative_depth", ref, mask)
    assert al.ok
    assert al.scale == pytest.approx(2.5, rel=1e-12)
    assert al.n_valid == raw.size - 4 - 6 - 16
    assert np.all(al.metric[0, :4] == 0)
    np.testing.assert_allclose(al.metric[3:], 2.5 * raw[3:], rtol=1e-6)


def test_relative_depth_weighted_median():
    raw = np.ones((1, 4))
    ref = np.array([[1.0, 2.0, 3.0, 4.0]])
    cfg = HybridConfig(min_valid_fraction=0.0)
    w = np.array([[1.0, 1.0, 1.0, 10.0]])
    al = align_teacher(raw, "relative_depth", ref, None, weights=w, cfg=cfg)
    assert al.scale == 4.0
    assert align_teacher(raw, "relative_depth", ref, None, cfg=cfg).scale == 2.5


def test_disparity_fit_recovers_scale_and_shift_exactly():
    p = _ramp(lo=0.2, hi=3.0)
    s, t = 0.4, 0.1
    depth = 1.0 / (s * p + t)
    al = align_teacher(p, "relative_disparity", depth, np.ones(p.shape, bool))
    assert al.ok and al.rule == "lsq_disparity"
    assert al.scale == pytest.approx(s, abs=1e-10)
    assert al.shift == pytest.approx(t, abs=1e-10)
    np.testing.assert_allclose(al.metric, depth, rtol=1e-6)
    assert al.n_nonpositive == 0


def test_disparity_weights_matter():
    p = _ramp(lo=0.2, hi=3.0)
    a = np.zeros(p.shape, bool)
    a[:, ::2] = True  # group A follows (0.4, 0.1), group B follows (0.8, 0.3)
    depth = np.where(a, 1.0 / (0.4 * p + 0.1), 1.0 / (0.8 * p + 0.3))
    mask = np.ones(p.shape, bool)
    only_a = align_teacher(p, "relative_disparity", depth, mask, weights=a.astype(float))
    only_b = align_teacher(p, "relative_disparity", depth, mask, weights=(~a).astype(float))
    both = align_teacher(p, "relative_disparity", depth, mask)
    assert (only_a.scale, only_a.shift) == pytest.approx((0.4, 0.1), abs=1e-10)
    assert (only_b.scale, only_b.shift) == pytest.approx((0.8, 0.3), abs=1e-10)
    assert 0.45 < both.scale < 0.75
    # weights 1 vs 3 pull the fit towards B compared with uniform weights
    tilted = align_teacher(p, "relative_disparity", depth, mask, weights=np.where(a, 1.0, 3.0))
    assert tilted.scale > both.scale


def test_disparity_nonpositive_fit_is_invalid_and_counted():
    p = _ramp(lo=1.0, hi=2.0)
    depth = 1.0 / (p - 0.5)        # s = 1, t = -0.5
    mask = np.ones(p.shape, bool)
    p2 = p.copy()
    p2[0, :3] = 0.2                # s p + t = -0.3 < 0 there
    p2[0, 3] = 0.5                 # exactly 0
    mask[0, :4] = False
    al = align_teacher(p2, "relative_disparity", depth, mask)
    assert al.ok and al.scale == pytest.approx(1.0) and al.shift == pytest.approx(-0.5)
    assert al.n_nonpositive == 4
    assert np.all(al.metric[0, :4] == 0) and np.all(np.isfinite(al.metric))
    assert np.all(al.metric[1:] > 0)


def test_metric_teacher_is_identity_and_cleans_invalid():
    raw = np.array([[1.5, np.nan, -1.0, 3.0]], np.float32)
    al = align_teacher(raw, "metric_depth", None, None)
    assert al.ok and al.rule == "identity" and al.scale == 1.0
    assert al.metric.tolist() == [[1.5, 0.0, 0.0, 3.0]]


def test_empty_mask_falls_back_without_nan():
    raw = _ramp()
    for kind in ("relative_depth", "relative_disparity"):
        al = align_teacher(raw, kind, raw * 2, np.zeros(raw.shape, bool))
        assert not al.ok and al.rule == "skip_teacher" and al.reason.startswith("too_few")
        assert al.n_valid == 0 and al.valid_fraction == 0.0
        assert al.scale == 0.0 and np.all(al.metric == 0)
        assert np.isfinite(al.scale) and np.isfinite(al.shift)


def test_too_few_pixels_fallback_rules():
    raw = _ramp()                     # 192 pixels; 9 valid = 4.7 % < 5 %
    ref = 2.0 * raw
    mask = np.zeros(raw.shape, bool)
    mask[0, :9] = True
    al = align_teacher(raw, "relative_depth", ref, mask)
    assert (al.ok, al.rule, al.n_valid) == (False, "skip_teacher", 9)
    assert al.valid_fraction == pytest.approx(9 / 192)
    mask[0, 9] = True                 # 10 pixels = 5.2 %: enough
    assert align_teacher(raw, "relative_depth", ref, mask).ok
    mask[0, 9] = False

    prev = AlignResult(np.zeros((0, 0), np.float32), 3.0, 0.0, True, "median", 100, 0.5,
                       "relative_depth")
    last = HybridConfig(fallback="last_scale")
    al = align_teacher(raw, "relative_depth", ref, mask, cfg=last, prev=prev)
    assert (al.ok, al.rule, al.scale) == (False, "last_scale", 3.0)
    np.testing.assert_allclose(al.metric, 3.0 * raw, rtol=1e-6)
    al = align_teacher(raw, "relative_depth", ref, mask, cfg=last, prev=None)
    assert al.rule == "skip_teacher" and "no_previous_scale" in al.reason
    # a disparity fit is not reused for relative depth
    prev_disp = AlignResult(prev.metric, 0.4, 0.1, True, "lsq_disparity", 100, 0.5,
                            "relative_disparity")
    al = align_teacher(raw, "relative_depth", ref, mask, cfg=last, prev=prev_disp)
    assert al.rule == "skip_teacher"

    glob = HybridConfig(fallback="global_scale", global_scale=1.5, global_shift=0.2)
    al = align_teacher(raw, "relative_depth", ref, mask, cfg=glob)
    assert (al.ok, al.rule, al.scale, al.shift) == (False, "global_scale", 1.5, 0.0)
    al = align_teacher(raw, "relative_disparity", ref, mask, cfg=glob)
    np.testing.assert_allclose(al.metric, 1.0 / (1.5 * raw + 0.2), rtol=1e-6)
    with pytest.raises(ValueError, match="global_scale"):
        HybridConfig(fallback="global_scale")


def test_degenerate_disparity_and_nan_inputs():
    raw = np.full((12, 16), 0.7)
    al = align_teacher(raw, "relative_disparity", np.full(raw.shape, 2.0),
                       np.ones(raw.shape, bool))
    assert not al.ok and al.reason == "degenerate_fit" and np.all(al.metric == 0)

    raw = _ramp()
    ref = 2.0 * raw
    raw[0, 0], ref[0, 1], raw[0, 2] = np.nan, np.nan, np.inf
    al = align_teacher(raw, "relative_depth", ref, np.ones(raw.shape, bool))
    assert al.ok and al.scale == pytest.approx(2.0) and al.n_valid == raw.size - 3
    assert np.all(np.isfinite(al.metric)) and al.metric[0, 0] == 0 and al.metric[0, 2] == 0


# --------------------------------------------------------------------------- eq. 3


def test_hybrid_target_source_map():
    cfg = HybridConfig()  # tau 0.5, d (0.05, 5), teacher up to 10 m
    tof = np.array([[2.0, 2.0, 2.0, 0.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.05]], np.float32)
    conf = np.array([[0.5, 0.4, 0.9, 0.9, 0.9, 0.1, 0.1, 0.1, 0.1, 0.9]], np.float32)
    teach = np.array([[3.0, 3.0, 3.0, 1.0, 1.0, np.nan, 12.0, 7.0, 0.04, 0.5]], np.float32)
    t = hybrid_target(tof, conf, teach, cfg)
    T, S, N = SOURCE_TOF, SOURCE_TEACHER, SOURCE_NONE
    assert t.source.tolist() == [[T, S, T, S, S, N, N, S, N, S]]
    assert t.depth.tolist() == [[2.0, 3.0, 2.0, 1.0, 1.0, 0, 0, 7.0, 0, 0.5]]
    assert t.mask.tolist() == (t.source != N).tolist()
    assert t.depth.dtype == np.float32 and t.source.dtype == np.uint8 and t.mask.dtype == bool

    alone = hybrid_target(tof, conf, None, cfg)
    assert alone.source.tolist() == [[T, N, T, N, N, N, N, N, N, N]]
    assert alone.depth[0, 0] == 2.0 and alone.depth[0, 1] == 0.0


def test_build_target_from_frames():
    gt = _ramp(lo=1.0, hi=4.0).astype(np.float32)
    tof = gt.copy()
    tof[:, :4] = 0.0
    conf = np.full(gt.shape, 0.9, np.float32)
    conf[:, -4:] = 0.2
    fr = Frame(FrameRef("s", 0), 0, rgb=np.zeros((*gt.shape, 3), np.uint8), tof=tof,
               conf=conf, gt=gt, teacher=gt / 2)
    target, al = build_target(fr, "relative_depth", HybridConfig())
    assert al.ok and al.scale == pytest.approx(2.0)
    assert np.all(target.source[:, :4] == SOURCE_TEACHER)
    assert np.all(target.source[:, -4:] == SOURCE_TEACHER)
    assert np.all(target.source[:, 4:-4] == SOURCE_TOF)
    np.testing.assert_allclose(target.depth, gt, rtol=1e-6)

    no_tof = Frame(FrameRef("s", 1), 0, rgb=fr.rgb, gt=gt * 2.5)  # 2.5 .. 10 m truth
    target, al = build_target(no_tof, None, HybridConfig())
    assert al is None
    assert np.all((target.source == SOURCE_TOF) == (gt * 2.5 < 10.0))  # gt_d_max = 10 m


def test_build_target_without_measured_depth():
    """No ToF and no truth: only a metric teacher gives targets, sized by the teacher (or the
    RGB); a frame with nothing to size a target from is a clear error."""
    teacher = np.full((3, 4), 2.0, np.float32)
    teacher[0, 0] = np.nan
    only_teacher = Frame(FrameRef("s", 0), 0, teacher=teacher)
    target, al = build_target(only_teacher, "metric_depth", HybridConfig())
    assert al is not None and al.rule == "identity"
    assert target.depth.shape == (3, 4)
    assert target.source[0, 0] == SOURCE_NONE and target.depth[0, 0] == 0
    assert np.all(target.source.reshape(-1)[1:] == SOURCE_TEACHER)
    np.testing.assert_array_equal(target.depth.reshape(-1)[1:], 2.0)

    rgb_only = Frame(FrameRef("s", 1), 0, rgb=np.zeros((5, 6, 3), np.uint8))
    target, al = build_target(rgb_only, None, HybridConfig())
    assert al is None and target.depth.shape == (5, 6) and not target.mask.any()

    with pytest.raises(ValueError, match="s/000002: frame has no rgb, depth or teacher"):
        build_target(Frame(FrameRef("s", 2), 0), None, HybridConfig())


def test_glass_aware_targets_put_a_see_through_pane_where_it_stands():
    # a clear pane 1.3 m ahead on a matte floor, a teacher that always looks through glass:
    # eq. 3 gives the glass pixels the teacher's room-behind depth; the glass-aware target
    # takes the pane's depth from its floor line, where the truth is
    from dataclasses import replace

    from distill.config import compose
    from distill.core.classes import GLASS
    from distill.core.glass import camera_ground
    from distill.data.hybrid import glass_contact_target
    from distill.sim.closed_loop import build_world

    cfg = compose("sim", ["scene=hazard_route", "scene.stations=1", "scene.kinds=[glass_pane]",
                          "scene.pedestrians=0", "scene.polished_fraction=0.0"])
    world = build_world(cfg, 0)
    world._teacher.cfg = replace(world._teacher.cfg, glass_mistake_prob=1.0,
                                 glass_blend_min=1.0)
    pane = world.scene.box_class == GLASS
    x0 = float(world.scene.box_min[pane, 0].min())
    y = float((world.scene.box_min[pane, 1].min() + world.scene.box_max[pane, 1].max()) / 2)
    f = world.render(0, 0.0, (x0 - 1.4, y, 0.0))
    frame = Frame(FrameRef("s", 0), 0, rgb=f.rgb, tof=f.tof.depth, conf=f.tof.conf,
                  teacher=f.teacher, seg=f.seg)
    hc = HybridConfig()
    target, _ = build_target(frame, "relative_depth", hc)
    glass = (f.seg == GLASS) & (target.source != SOURCE_TOF) & (f.gt > 0)
    assert glass.sum() > 200
    err = lambda t: np.median(np.abs(t[glass] - f.gt[glass]) / f.gt[glass])   # noqa: E731
    assert err(target.depth) > 0.5                   # the room behind, not the pane
    ground = camera_ground(world.camera.K, f.seg.shape, world.T_base_camera)
    n = glass_contact_target(target, f.seg, ground, hc)
    assert n >= 0.8 * glass.sum() and err(target.depth) < 0.03
    assert np.all(target.source[glass & (target.depth > 0)] == SOURCE_TEACHER)
    with pytest.raises(ValueError, match="shape"):
        glass_contact_target(target, f.seg[:-1], ground, hc)
