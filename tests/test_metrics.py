"""Depth and segmentation metrics against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from distill.core.metrics import DepthMetrics, SegMetrics


def test_depth_metrics_by_hand():
    gt = np.array([[1.0, 2.0], [4.0, 0.0]])  # the 0 is no truth
    pred = np.array([[1.1, 1.5], [4.0, 3.0]])
    m = DepthMetrics()
    m.update(pred, gt)
    r = m.compute()
    err = np.array([0.1, -0.5, 0.0])
    g = np.array([1.0, 2.0, 4.0])
    assert r["abs_rel"] == pytest.approx(np.mean(np.abs(err) / g))  # (0.1 + 0.25 + 0) / 3
    assert r["sq_rel"] == pytest.approx(np.mean(err ** 2 / g))
    assert r["rmse"] == pytest.approx(np.sqrt((0.01 + 0.25) / 3))
    assert r["mae"] == pytest.approx(0.6 / 3)
    e = np.log([1.1, 1.5, 4.0]) - np.log(g)
    assert r["rmse_log"] == pytest.approx(np.sqrt(np.mean(e ** 2)))
    assert r["silog"] == pytest.approx(100 * np.sqrt(np.mean(e ** 2) - np.mean(e) ** 2))
    # ratios 1.1, 1.333, 1.0: two under 1.25, all three under 1.5625
    assert r["delta1"] == pytest.approx(2 / 3) and r["delta2"] == 1.0
    assert r["images"] == 1 and r["skipped"] == 0


def test_per_image_then_averaged_and_empty_images_skipped():
    gt = np.stack([np.full((2, 2), 2.0), np.zeros((2, 2)), np.full((2, 2), 1.0)])
    pred = np.stack([np.full((2, 2), 3.0), np.ones((2, 2)), np.full((2, 2), 1.0)])
    m = DepthMetrics()
    m.update(torch.tensor(pred)[:, None], torch.tensor(gt)[:, None])
    r = m.compute()
    assert r["abs_rel"] == pytest.approx((0.5 + 0.0) / 2)  # mean of per-image values
    assert r["skipped"] == 1 and r["images"] == 2
    empty = DepthMetrics()
    empty.update(np.ones((2, 2)), np.zeros((2, 2)))
    assert empty.compute()["rmse"] is None and empty.compute()["skipped"] == 1


def test_alignment_and_bands():
    gt = np.array([[1.0, 2.0, 4.0]])
    m = DepthMetrics(alignment="median")
    m.update(gt * 3.0, gt)  # scale-only error vanishes after median scaling
    assert m.compute()["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    m = DepthMetrics(alignment="lsq")
    m.update(gt * 2.0 + 1.0, gt)
    assert m.compute()["rmse"] == pytest.approx(0.0, abs=1e-9)
    near = DepthMetrics(band=(0.3, 1.0))
    near.update(np.array([[0.5, 2.0]]), np.array([[0.4, 2.0]]))
    assert near.compute()["mae"] == pytest.approx(0.1)  # only the 0.4 m pixel counts
    with pytest.raises(ValueError, match="alignment"):
        DepthMetrics(alignment="mean")


def test_states_merge_like_one_pass():
    rng = np.random.default_rng(0)
    gt, pred = rng.uniform(0.5, 5, (4, 3, 3)), rng.uniform(0.5, 5, (4, 3, 3))
    whole, a, b = DepthMetrics(), DepthMetrics(), DepthMetrics()
    whole.update(pred, gt)
    a.update(pred[:2], gt[:2])
    b.update(pred[2:], gt[2:])
    a.merge(b)
    assert a.compute() == pytest.approx(whole.compute())


def test_segmentation_iou_by_hand():
    target = np.array([[0, 0, 1, 255], [1, 2, 2, 2]])
    pred = np.array([[0, 1, 1, 3], [1, 2, 2, 0]])
    s = SegMetrics()
    s.update(pred, target)
    r = s.compute()
    # class 0: tp 1, fp 1 (the last pixel), fn 1 -> 1/3; class 1: tp 2, fp 1 -> 2/3;
    # class 2: tp 2, fn 1 -> 2/3; classes 3..5 absent from truth and prediction (the 3 was
    # predicted on an ignored pixel) -> left out of the mean
    assert r["iou"]["floor"] == pytest.approx(1 / 3)
    assert r["iou"]["wall"] == pytest.approx(2 / 3) and r["iou"]["person"] == pytest.approx(2 / 3)
    assert r["iou"]["furniture"] is None
    assert r["miou"] == pytest.approx((1 / 3 + 2 / 3 + 2 / 3) / 3)
    logits = torch.nn.functional.one_hot(torch.tensor(pred).clamp(max=5), 6).permute(2, 0, 1)
    s2 = SegMetrics()
    s2.update(logits[None].float(), torch.tensor(target)[None])
    assert s2.compute()["miou"] == pytest.approx(r["miou"])
