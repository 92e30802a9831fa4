"""Distillation losses (paper eq. 4): every term against values computed by hand."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch

from distill.config import ConfigError, compose, conf_dir
from distill.losses import (
    DistillObjective,
    KendallWeights,
    LossConfig,
    berhu_loss,
    edge_aware_smoothness,
    segmentation_ce,
)
from distill.losses.objective import TERM_KEYS

LN6, LN2 = math.log(6.0), math.log(2.0)


def t(rows, requires_grad=False):
    """(1, 1, H, W) float tensor from nested rows."""
    x = torch.tensor(rows, dtype=torch.float32).view(1, 1, len(rows), len(rows[0]))
    return x.requires_grad_(requires_grad)


# --- berHu --------------------------------------------------------------------------------

def test_berhu_piecewise_by_hand_with_boundary_and_gradient():
    # r = 0.5, 1.0, 1.5, 2.0; threshold 0.5 -> c = 0.5 * 2 = 1 (exact in float)
    pred = t([[0.5, 1.0], [1.5, 2.0]], requires_grad=True)
    target = torch.zeros_like(pred)
    mask = torch.ones_like(pred, dtype=torch.bool)
    loss = berhu_loss(pred, target, mask, threshold=0.5)
    # linear 0.5, boundary |r| = c -> 1.0, quadratic (2.25 + 1) / 2, (4 + 1) / 2
    assert loss.item() == pytest.approx((0.5 + 1.0 + 1.625 + 2.5) / 4)
    loss.backward()
    # d/dr: sign(r) on the L1 side (and at |r| = c), r / c on the quadratic side; c detached
    assert pred.grad.flatten().tolist() == pytest.approx([0.25, 0.25, 0.375, 0.5])


def test_berhu_continuous_at_the_switch_point():
    mask = torch.ones(1, 1, 1, 2, dtype=torch.bool)
    target = torch.zeros(1, 1, 1, 2)
    values = []
    for r in (1.0 - 1e-4, 1.0 + 1e-4):   # c = 0.5 * 2 = 1 from the fixed residual 2
        values.append(berhu_loss(t([[r, 2.0]]), target, mask, threshold=0.5).item() * 2 - 2.5)
    assert values[0] == pytest.approx(1.0 - 1e-4, abs=1e-6)   # |r|
    assert values[1] == pytest.approx(((1 + 1e-4) ** 2 + 1) / 2, abs=1e-6)   # (r^2+c^2)/2c
    assert values[1] - values[0] == pytest.approx(2e-4, abs=1e-5)   # slope 1 on both sides


def test_berhu_uses_only_valid_pixels_for_threshold_and_mean():
    # two images; invalid pixels carry a huge residual and NaN targets that must not leak
    pred = torch.tensor([[[[0.5, 9.0]]], [[[-1.0, 7.0]]]])
    target = torch.tensor([[[[0.0, 100.0]]], [[[0.0, float("nan")]]]])
    mask = torch.tensor([[[[True, False]]], [[[True, False]]]])
    loss = berhu_loss(pred, target, mask)   # threshold 0.2, batch max |r| = 1 -> c = 0.2
    # both residuals quadratic: (0.25 + 0.04) / 0.4, (1 + 0.04) / 0.4
    assert loss.item() == pytest.approx((0.725 + 2.6) / 2)


def test_berhu_empty_mask_and_perfect_prediction_are_finite_zeros_with_grad():
    pred = t([[1.0, 2.0, 3.0]], requires_grad=True)
    empty = berhu_loss(pred, torch.zeros_like(pred), torch.zeros_like(pred, dtype=torch.bool))
    assert empty.item() == 0.0 and empty.requires_grad
    empty.backward()
    assert torch.equal(pred.grad, torch.zeros_like(pred))
    pred.grad = None
    perfect = berhu_loss(pred, pred.detach().clone(), torch.ones_like(pred, dtype=torch.bool))
    assert perfect.item() == 0.0
    perfect.backward()
    assert torch.isfinite(pred.grad).all()


def test_berhu_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="same shape"):
        berhu_loss(torch.zeros(1, 1, 2, 2), torch.zeros(1, 1, 2, 3),
                   torch.ones(1, 1, 2, 2, dtype=torch.bool))


# --- cross-entropy ------------------------------------------------------------------------

def _logits():
    # pixel A: all zeros (p = 1/6 each); pixel B: class 0 logit ln 5 (p0 = 5/10 = 1/2,
    # p_other = 1/10); pixel C: anything (ignored)
    logits = torch.zeros(1, 6, 1, 3)
    logits[0, 0, 0, 1] = math.log(5.0)
    logits[0, :, 0, 2] = torch.arange(6.0) * 10
    return logits.requires_grad_(True)


def test_ce_by_hand_with_ignore_and_class_weights():
    labels = torch.tensor([[[1, 0, 255]]])
    plain = segmentation_ce(_logits(), labels)
    assert plain.item() == pytest.approx((LN6 + LN2) / 2)
    weights = [2.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # class 0 (pixel B) counts double
    weighted = segmentation_ce(_logits(), labels, weights)
    assert weighted.item() == pytest.approx((1.0 * LN6 + 2.0 * LN2) / 3.0)
    assert weighted.item() < plain.item()      # the easier pixel got more weight
    # (B, 1, H, W) labels are accepted too
    assert segmentation_ce(_logits(), labels[:, None]).item() == pytest.approx(plain.item())


def test_ce_all_ignored_is_a_finite_zero_with_grad():
    for weights in (None, [1.0, 2.0, 3.0, 1.0, 1.0, 1.0]):
        logits = _logits()
        loss = segmentation_ce(logits, torch.full((1, 1, 3), 255), weights)
        assert loss.item() == 0.0 and loss.requires_grad
        loss.backward()
        assert torch.equal(logits.grad, torch.zeros_like(logits))


def test_ce_rejects_labels_outside_the_classes():
    with pytest.raises(ValueError, match="outside"):
        segmentation_ce(_logits(), torch.tensor([[[1, 7, 255]]]))
    with pytest.raises(ValueError, match="do not match"):
        segmentation_ce(_logits(), torch.tensor([[[1, 0]]]))
    with pytest.raises(ValueError, match="class_weights"):
        segmentation_ce(_logits(), torch.tensor([[[1, 0, 0]]]), [1.0, 2.0])


# --- smoothness ---------------------------------------------------------------------------

def test_smoothness_zero_on_constant_depth():
    image = torch.rand(2, 3, 4, 5)
    assert edge_aware_smoothness(torch.full((2, 1, 4, 5), 3.0), image).item() == 0.0
    zeros = torch.zeros(2, 1, 4, 5, requires_grad=True)   # zero mean: guarded, no NaN
    loss = edge_aware_smoothness(zeros, image)
    loss.backward()
    assert loss.item() == 0.0 and torch.isfinite(zeros.grad).all()


def test_smoothness_by_hand_lower_at_image_edges():
    depth = t([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])   # mean 2 -> 0.5, 1, 1.5: |dx| = 0.5
    flat = torch.zeros(1, 3, 2, 3)
    assert edge_aware_smoothness(depth, flat).item() == pytest.approx(0.5)   # dy = 0
    edge = flat.clone()
    edge[..., 2] = 1.0                     # an edge of 1 (all channels) between columns 1, 2
    expected = (0.5 + 0.5 * math.exp(-1.0)) / 2
    assert edge_aware_smoothness(depth, edge).item() == pytest.approx(expected)
    assert edge_aware_smoothness(depth * 5.0, edge).item() == pytest.approx(expected)  # scale


def test_smoothness_y_direction_channel_mean():
    depth = t([[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]])   # mean 2 -> 0.5 / 1.5: |dy| = 1
    image = torch.zeros(1, 3, 2, 3)
    image[0, 0, 1] = 2.0                   # y edge of 2 in one channel: mean over RGB 2/3
    assert edge_aware_smoothness(depth, image).item() == pytest.approx(math.exp(-2.0 / 3.0))


def test_smoothness_rejects_mismatched_image():
    with pytest.raises(ValueError, match="does not match"):
        edge_aware_smoothness(torch.ones(1, 1, 2, 3), torch.ones(1, 3, 4, 6))


# --- Kendall weighting --------------------------------------------------------------------

def _kendall(s_d, s_s):
    k = KendallWeights(-2.0, 2.0)
    with torch.no_grad():
        k.log_var_depth.fill_(s_d)
        k.log_var_seg.fill_(s_s)
    return k


def test_kendall_matches_eq4_by_hand_and_gradients_flow():
    k = _kendall(0.5, -1.0)
    l_d = torch.tensor(2.0, requires_grad=True)
    l_s = torch.tensor(3.0, requires_grad=True)
    total = k(l_d, l_s)
    # 0.5 e^-0.5 * 2 + e^1 * 3 + 0.5 * 0.5 + 0.5 * (-1)
    assert total.item() == pytest.approx(math.exp(-0.5) + 3 * math.e + 0.25 - 0.5)
    w_d, w_s = k.weights()
    assert (w_d.item(), w_s.item()) == pytest.approx((0.5 * math.exp(-0.5), math.e))
    total.backward()
    assert k.log_var_depth.grad.item() == pytest.approx(-0.5 * math.exp(-0.5) * 2 + 0.5)
    assert k.log_var_seg.grad.item() == pytest.approx(-math.e * 3 + 0.5)
    assert l_d.grad.item() == pytest.approx(0.5 * math.exp(-0.5))
    assert l_s.grad.item() == pytest.approx(math.e)


def test_kendall_clamp_value_outside_and_gradient_rule():
    k = _kendall(3.0, -5.0)                  # both outside [-2, 2]: values are clamped
    total = k(torch.tensor(2.0), torch.tensor(3.0))
    assert total.item() == pytest.approx(0.5 * math.exp(-2) * 2 + math.exp(2) * 3 + 1.0 - 1.0)
    assert [w.item() for w in k.weights()] == pytest.approx([0.5 * math.exp(-2), math.exp(2)])
    total.backward()
    assert k.log_var_depth.grad.item() == 0.0 and k.log_var_seg.grad.item() == 0.0
    # exactly on the boundary the gradient is the true one (plain torch.clamp gives 0 there)
    k = _kendall(2.0, -2.0)
    k(torch.tensor(2.0), torch.tensor(3.0)).backward()
    assert k.log_var_depth.grad.item() == pytest.approx(-0.5 * math.exp(-2) * 2 + 0.5)
    assert k.log_var_seg.grad.item() == pytest.approx(-math.exp(2) * 3 + 0.5)


def test_kendall_project_keeps_parameters_in_range_and_boundary_is_not_sticky():
    k = _kendall(3.0, -5.0)
    k.project_()
    assert (k.log_var_depth.item(), k.log_var_seg.item()) == (2.0, -2.0)
    opt = torch.optim.SGD(k.parameters(), lr=1.0)
    # a large depth loss pushes s_d up (grad 0.5 - 0.5 e^-2 * 100 < 0): out, projected back
    opt.zero_grad()
    k(torch.tensor(100.0), torch.tensor(0.0)).backward()
    opt.step()
    assert k.log_var_depth.item() > 2.0 and k.log_var_seg.item() < -2.0   # before projecting
    k.project_()
    assert (k.log_var_depth.item(), k.log_var_seg.item()) == (2.0, -2.0)
    # a small depth loss pulls s_d back inside: grad 0.5 - 0.5 e^-2 * 0.01
    opt.zero_grad()
    k(torch.tensor(0.01), torch.tensor(0.0)).backward()
    opt.step()
    k.project_()
    assert k.log_var_depth.item() == pytest.approx(2.0 - (0.5 - 0.005 * math.exp(-2)))


# --- the objective ------------------------------------------------------------------------

def _batch_and_out():
    depth = t([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], requires_grad=True)
    target = depth.detach().clone()
    target[0, 0, 0, 0] = 1.5                 # the one valid residual r = -0.5, c = 0.1
    mask = torch.zeros_like(depth, dtype=torch.bool)
    mask[0, 0, 0, 0] = True
    seg = torch.tensor([[[0, 1, 2], [255, 255, 5]]])
    logits = torch.zeros(1, 6, 2, 3, requires_grad=True)   # CE ln 6 on every labelled pixel
    batch = {"image": torch.zeros(1, 3, 2, 3), "target": target, "target_mask": mask,
             "seg": seg}
    return SimpleNamespace(depth=depth, seg_logits=logits), batch


BERHU = (0.25 + 0.01) / 0.2                  # (r^2 + c^2) / 2c
SMOOTH = 0.5                                 # the ramp of test_smoothness_by_hand


def test_objective_eq4_by_hand_and_grads_to_kendall_parameters():
    cfg = compose("loss/default").loss
    objective = DistillObjective(cfg)
    out, batch = _batch_and_out()
    result = objective(out, batch)
    assert set(result.terms) == set(TERM_KEYS)
    # at init s_d = s_s = 0: 0.5 * berHu + CE + 0 + 0 + 0.1 * smooth
    assert result.total.item() == pytest.approx(0.5 * BERHU + LN6 + 0.1 * SMOOTH)
    scalars = result.scalars()
    assert scalars["berhu"] == pytest.approx(BERHU)
    assert scalars["ce"] == pytest.approx(LN6)
    assert scalars["smooth"] == pytest.approx(SMOOTH)
    assert scalars["kendall_depth_weight"] == pytest.approx(0.5)
    assert scalars["kendall_seg_weight"] == pytest.approx(1.0)
    assert scalars["log_var_depth"] == scalars["log_var_seg"] == 0.0
    assert not any(v.requires_grad for v in result.terms.values())   # logging only
    result.total.backward()
    assert objective.kendall.log_var_depth.grad.item() == pytest.approx(-0.5 * BERHU + 0.5)
    assert objective.kendall.log_var_seg.grad.item() == pytest.approx(-LN6 + 0.5)
    assert out.depth.grad is not None and out.seg_logits.grad is not None
    assert len(list(objective.parameters())) == 2


def test_the_uncertainty_term_by_hand_and_it_leaves_the_depth_gradient_alone():
    """With log_b in the output: + lambda * mean(exp(-s) rho + s) over the valid pixels,
    rho detached; s's gradient is 1 - exp(-s) rho (zero at s = log rho); the depth head's
    gradient is the one it gets without the head."""
    cfg = compose("loss/default").loss
    out, batch = _batch_and_out()
    plain = DistillObjective(cfg)(out, batch)
    plain.total.backward()
    grad_plain = out.depth.grad.clone()
    out2, batch = _batch_and_out()
    log_b = torch.zeros_like(out2.depth, requires_grad=True)       # s = 0: b = 1 m
    res = DistillObjective(cfg)(SimpleNamespace(depth=out2.depth, seg_logits=out2.seg_logits,
                                                log_b=log_b), batch)
    assert res.scalars()["uncertainty"] == pytest.approx(BERHU)     # exp(0) * rho + 0
    assert res.total.item() == pytest.approx(plain.total.item() + BERHU)
    res.total.backward()
    assert torch.equal(out2.depth.grad, grad_plain)
    g = log_b.grad
    assert g[0, 0, 0, 0].item() == pytest.approx(1.0 - BERHU)      # the one valid pixel
    assert g.abs().sum().item() == pytest.approx(abs(1.0 - BERHU))  # nothing elsewhere
    assert plain.scalars()["uncertainty"] == 0.0
    with pytest.raises(ConfigError, match="lambda_uncertainty"):
        DistillObjective(compose("loss/default", ["loss.lambda_uncertainty=-1"]).loss)


def test_objective_fixed_weights_ablation_and_class_weights():
    cfg = compose("loss/default", ["loss.kendall=false", "loss.depth_weight=2.0",
                                   "loss.seg_weight=3.0"]).loss
    objective = DistillObjective(cfg)
    assert list(objective.parameters()) == []
    out, batch = _batch_and_out()
    result = objective(out, batch)
    assert result.total.item() == pytest.approx(2 * BERHU + 3 * LN6 + 0.1 * SMOOTH)
    assert result.scalars()["kendall_seg_weight"] == 3.0
    objective.project_()   # a no-op without Kendall weighting
    # class weights change CE only through the per-pixel losses: all equal here -> ln 6
    weighted = DistillObjective(compose("loss/default",
                                        ["loss.class_weights=[1,2,1,1,1,9]"]).loss)
    assert weighted(out, batch).terms["ce"].item() == pytest.approx(LN6)
    out.seg_logits.data[0, 5] = 1.0
    # labels 0, 1, 2 (weights 1, 2, 1): -ln(1 / (e + 5)); label 5 (weight 9): -ln(e / (e + 5))
    expected = (4 * math.log(math.e + 5) + 9 * (math.log(math.e + 5) - 1)) / 13
    assert weighted(out, batch).terms["ce"].item() == pytest.approx(expected)


def test_objective_batch_without_targets_or_labels_is_finite():
    objective = DistillObjective()
    out, batch = _batch_and_out()
    batch["target_mask"] = torch.zeros_like(batch["target_mask"])
    batch["seg"] = torch.full_like(batch["seg"], 255)
    result = objective(out, batch)
    assert result.terms["berhu"].item() == 0.0 and result.terms["ce"].item() == 0.0
    assert result.total.item() == pytest.approx(0.1 * SMOOTH)
    result.total.backward()
    assert torch.isfinite(out.depth.grad).all() and torch.isfinite(out.seg_logits.grad).all()


def test_config_keys_and_validation():
    import yaml

    keys = set(yaml.safe_load((conf_dir() / "loss" / "default.yaml").read_text()))
    assert keys == set(LossConfig.__dataclass_fields__)
    assert LossConfig() == DistillObjective(compose("loss/default").loss).cfg
    with pytest.raises(ConfigError, match="unknown keys"):
        DistillObjective({"berhu_treshold": 0.2})
    with pytest.raises(ConfigError, match="class_weights"):
        DistillObjective({"class_weights": [1.0, 2.0]})
    with pytest.raises(ConfigError, match="only apply"):
        DistillObjective({"depth_weight": 2.0})
    with pytest.raises(ConfigError, match="log_var_min"):
        DistillObjective({"log_var_min": 2.0, "log_var_max": -2.0})
    with pytest.raises(KeyError, match="target_mask"):
        out, batch = _batch_and_out()
        del batch["target_mask"]
        DistillObjective()(out, batch)


def test_objective_on_a_real_dataset_batch(tiny_store):
    from torch.utils.data import DataLoader

    from distill.data.dataset import FrameDataset

    batch = next(iter(DataLoader(FrameDataset(tiny_store, split=None, size=(6, 8)),
                                 batch_size=2)))
    torch.manual_seed(0)
    depth = (torch.rand(2, 1, 6, 8) + 0.5).requires_grad_(True)
    logits = torch.randn(2, 6, 6, 8, requires_grad=True)
    objective = DistillObjective()
    result = objective(SimpleNamespace(depth=depth, seg_logits=logits), batch)
    scalars = result.scalars()
    assert all(math.isfinite(v) for v in scalars.values())
    assert scalars["berhu"] > 0 and scalars["ce"] > 0 and scalars["smooth"] > 0
    result.total.backward()
    assert objective.kendall.log_var_depth.grad is not None
    assert depth.grad.abs().sum() > 0 and logits.grad.abs().sum() > 0
