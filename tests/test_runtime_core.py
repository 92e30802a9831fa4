"""Runtime core: validity, scale calibration, fusion and back-projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from distill.core.validity import ValidityConfig, valid_mask
from distill.runtime.backproject import BackProjector, CloudConfig, pointcloud2
from distill.runtime.calibrate import (
    CalibrationConfig,
    ScaleCalibrator,
    ScaleEstimate,
    apply_scale,
    fit_scale,
)
from distill.runtime.fuse import SOURCE_LEARNED, SOURCE_NONE, SOURCE_TOF, fuse, resize_prediction


def test_validity_rejects_nan_inf_negative_and_low_confidence():
    d = np.array([[1.0, np.nan, np.inf, -1.0], [0.05, 5.0, 4.99, 0.3]], np.float32)
    c = np.array([[0.9, 0.9, 0.9, 0.9], [0.9, 0.9, 0.5, 0.49]], np.float32)
    m, used = valid_mask(d, c, ValidityConfig())
    assert used
    assert m.tolist() == [[True, False, False, False], [False, False, True, False]]
    m2, used2 = valid_mask(d, None, ValidityConfig())   # no confidence image: range only
    assert not used2 and m2[1, 3]
    with pytest.raises(ValueError, match="differ in size"):
        valid_mask(d, c[:, :2], ValidityConfig())


def _scene(rng, n=4000):
    truth = rng.uniform(0.5, 4.0, n)
    return truth


def test_median_rule_is_eq1_and_robust_resists_outliers():
    rng = np.random.default_rng(0)
    truth = _scene(rng)
    pred = truth / 2.5                       # a metric model off by a factor 2.5
    valid = np.ones_like(truth, bool)
    cfg = CalibrationConfig(rule="median")
    s, t, n = fit_scale(truth, pred, valid, cfg)
    assert s == pytest.approx(np.median(truth / pred)) and t == 0 and n == len(truth)
    assert s == pytest.approx(2.5)
    # noisy ToF, and 40 % of the returns come from behind glass (2x too far): the median
    # drifts towards the outliers, the biweight does not
    bad = truth * (1 + 0.05 * rng.standard_normal(len(truth)))
    bad[: int(0.4 * len(bad))] *= 2.0
    s_med = fit_scale(bad, pred, valid, cfg)[0]
    s_rob = fit_scale(bad, pred, valid, CalibrationConfig(rule="robust"))[0]
    assert abs(s_med - 2.5) > 0.1
    assert abs(s_rob - 2.5) < 0.03
    # predictions <= eps are left out (eq. 1)
    p0 = pred.copy()
    p0[:100] = 0.0
    assert fit_scale(truth, p0, valid, cfg)[2] == len(truth) - 100


def test_lsq_in_disparity_space_recovers_scale_and_shift():
    rng = np.random.default_rng(1)
    truth = _scene(rng)
    s_true, t_true = 0.7, 0.05
    disp = (1.0 / truth - t_true) / s_true   # the model's relative disparity
    cfg = CalibrationConfig(rule="lsq", kind="relative_disparity")
    s, t, _ = fit_scale(truth, disp, np.ones_like(truth, bool), cfg)
    assert s == pytest.approx(s_true, rel=1e-6) and t == pytest.approx(t_true, abs=1e-6)
    est = ScaleEstimate(s, t, "lsq", "ok", affine=True)
    np.testing.assert_allclose(apply_scale(disp.astype(np.float32), est,
                                           "relative_disparity"), truth, rtol=1e-4)


def test_max_samples_bounds_the_fit():
    rng = np.random.default_rng(2)
    truth = rng.uniform(0.5, 4.0, (576, 640)).astype(np.float32)
    valid = rng.random(truth.shape) < 0.5
    s, _, n = fit_scale(truth, truth / 3.0, valid, CalibrationConfig(max_samples=5000))
    assert n <= 5000 and s == pytest.approx(3.0, rel=1e-5)


def test_calibrator_filters_gates_holds_and_drops():
    cfg = CalibrationConfig(rule="median", smoothing=0.5, gate_ratio=1.5, gate_patience=3,
                            min_coverage=0.05, max_hold_s=0.5, metric_policy="median")
    cal = ScaleCalibrator(cfg)
    truth = np.linspace(0.5, 4.0, 2000).astype(np.float32)
    ok = np.ones(truth.shape, bool)
    e = cal.update(truth, truth / 2.0, ok, 0.0)
    assert (e.health, e.rule) == ("ok", "median") and e.scale == pytest.approx(2.0)
    e = cal.update(truth, truth / 2.2, ok, 0.1)          # filtered in log space
    assert e.scale == pytest.approx(math.exp(0.5 * math.log(2) + 0.5 * math.log(2.2)))
    before = e.scale
    e = cal.update(truth, truth / 6.0, ok, 0.2)          # a jump: gated, scale kept
    assert e.health == "gated" and e.scale == pytest.approx(before) and e.raw_scale == 6.0
    cal.update(truth, truth / 6.0, ok, 0.3)
    e = cal.update(truth, truth / 6.0, ok, 0.4)          # persistent: accepted
    assert e.health == "ok" and e.scale == pytest.approx(6.0)
    few = np.zeros(truth.shape, bool)
    few[:20] = True                                       # 1 % coverage
    e = cal.update(truth, truth / 6.0, few, 0.6)
    assert (e.health, e.rule) == ("held", "held") and e.scale == pytest.approx(6.0)
    e = cal.update(truth, truth / 6.0, few, 1.0)          # held longer than 0.5 s
    assert e.health == "lost" and e.scale is None
    assert e.counts["low_coverage"] == 2 and e.counts["gated"] == 3
    assert apply_scale(truth, e, "metric_depth").max() == 0.0
    cold = ScaleCalibrator(cfg).update(truth, truth, few, 0.0)
    assert cold.health == "cold" and cold.scale is None


def test_fusion_keeps_tof_and_fills_only_holes():
    tof = np.array([[1.0, 0.0, 2.0], [0.0, 0.0, 3.0]], np.float32)
    valid = tof > 0
    learned = np.array([[9.0, 1.5, 9.0], [20.0, 0.01, 9.0]], np.float32)
    fused, src = fuse(tof, valid, learned, d_min=0.05, learned_max=10.0)
    assert fused.tolist() == [[1.0, 1.5, 2.0], [0.0, 0.0, 3.0]]
    assert src.tolist() == [[SOURCE_TOF, SOURCE_LEARNED, SOURCE_TOF],
                            [SOURCE_NONE, SOURCE_NONE, SOURCE_TOF]]
    f2, s2 = fuse(tof, valid, None, 0.05, 10.0)
    assert (s2 == SOURCE_LEARNED).sum() == 0 and f2[0, 1] == 0
    p = resize_prediction(np.full((2, 4), np.nan, np.float32), (4, 8))
    assert p.shape == (4, 8) and np.isfinite(p).all()
    with pytest.raises(ValueError, match="resize it first"):
        fuse(tof, valid, learned[:, :2], 0.05, 10.0)


def test_backprojection_by_hand_and_height_band():
    K = np.array([[100.0, 0, 2.0], [0, 100.0, 1.0], [0, 0, 1]])
    # optical frame -> base: z forward -> x, x right -> -y, y down -> -z; camera 0.5 m up
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[:3, 3] = [0.1, 0.0, 0.5]
    bp = BackProjector(K, (3, 5), T, CloudConfig(z_min=0.05, z_max=2.0))
    depth = np.zeros((3, 5), np.float32)
    depth[1, 2] = 2.0            # the principal point: straight ahead
    depth[2, 4] = 1.0            # right and below
    depth[0, 0] = 400.0          # far above the band: X up by (1-0)*400/100 = 4 m
    pts, src = bp.points(depth, np.full((3, 5), 1, np.uint8))
    assert len(pts) == 2 and (src == 1).all()
    np.testing.assert_allclose(pts[0], [2.1, 0.0, 0.5], atol=1e-6)
    # u=4: X = (4-2)*1/100 = 0.02 right -> y = -0.02; v=2: Y = 0.01 down -> z = 0.49
    np.testing.assert_allclose(pts[1], [1.1, -0.02, 0.49], atol=1e-6)
    msg = pointcloud2(pts)
    assert msg["point_step"] == 12 and msg["row_step"] == 24 and len(msg["data"]) == 24
    assert np.frombuffer(msg["data"], "<f4").reshape(-1, 3).tolist() == pts.tolist()


def test_voxel_downsampling_keeps_one_point_per_voxel():
    K = np.array([[50.0, 0, 16.0], [0, 50.0, 12.0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[2, 3] = 1.0
    depth = np.full((24, 32), 2.0, np.float32)
    dense, _ = BackProjector(K, depth.shape, T).points(depth)
    sparse, _ = BackProjector(K, depth.shape, T, CloudConfig(voxel=0.2)).points(depth)
    keys = np.floor(sparse / 0.2).astype(int)
    assert len(np.unique(keys, axis=0)) == len(sparse) < len(dense)
    assert len(np.unique(np.floor(dense / 0.2).astype(int), axis=0)) == len(sparse)
