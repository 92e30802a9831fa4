"""The compact student's training objective (paper eq. 4): berHu depth loss, segmentation
cross-entropy and edge-aware smoothness, combined by clamped Kendall uncertainty weighting.

``DistillObjective(cfg)(out, batch)`` takes the student's output (``.depth`` (B, 1, H, W),
``.seg_logits`` (B, 6, H, W)) and a batch of :mod:`distill.data.dataset` dicts
(``image``, ``target``, ``target_mask``, ``seg``) and returns a :class:`LossResult`.
It holds the two learnable log-variances: give its parameters to the optimizer (without
weight decay) and call :meth:`DistillObjective.project_` after every optimizer step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import torch
from torch import nn

from distill.config import ConfigError, to_dataclass
from distill.core.classes import NUM_CLASSES
from distill.losses.berhu import berhu_per_pixel, heteroscedastic_berhu
from distill.losses.kendall import KendallWeights
from distill.losses.segmentation import segmentation_ce
from distill.losses.smoothness import edge_aware_smoothness

TERM_KEYS = ("berhu", "ce", "smooth", "kendall_depth_weight", "kendall_seg_weight",
             "log_var_depth", "log_var_seg", "uncertainty")
BATCH_KEYS = ("image", "target", "target_mask", "seg")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass
class LossConfig:
    """``conf/loss/default.yaml``. kendall=False replaces the learned weights by the fixed
    ``depth_weight * L_d + seg_weight * L_s`` (ablations); those two only apply then."""

    berhu_threshold: float = 0.2     # c = threshold * max |r| per batch
    lambda_smooth: float = 0.1       # lambda_e of eq. 4
    class_weights: tuple[float, ...] | None = None   # NUM_CLASSES CE weights, None = uniform
    log_var_min: float = -2.0        # Kendall log-variance clamp range
    log_var_max: float = 2.0
    kendall: bool = True
    depth_weight: float = 1.0        # fixed weights, kendall=False only
    seg_weight: float = 1.0
    lambda_uncertainty: float = 1.0  # the uncertainty head's term (model.uncertainty only)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "kendall":
                if not isinstance(value, bool):
                    raise ConfigError(f"loss.kendall must be true or false, got {value!r}")
            elif f.name != "class_weights" and not _number(value):
                raise ConfigError(f"loss.{f.name} must be a finite number, got {value!r}")
        if not 0.0 < self.berhu_threshold <= 1.0:
            raise ConfigError(f"loss.berhu_threshold must be in (0, 1], got {self.berhu_threshold}")
        if self.lambda_smooth < 0:
            raise ConfigError(f"loss.lambda_smooth must be >= 0, got {self.lambda_smooth}")
        if not self.log_var_min < self.log_var_max:
            raise ConfigError(f"loss.log_var_min ({self.log_var_min}) must be < "
                              f"loss.log_var_max ({self.log_var_max})")
        if self.depth_weight < 0 or self.seg_weight < 0:
            raise ConfigError(f"loss.depth_weight and loss.seg_weight must be >= 0, got "
                              f"{self.depth_weight} and {self.seg_weight}")
        if self.kendall and (self.depth_weight != 1.0 or self.seg_weight != 1.0):
            raise ConfigError("loss.depth_weight and loss.seg_weight only apply with "
                              "loss.kendall=false (Kendall weighting learns the weights)")
        if self.class_weights is not None:
            weights = self.class_weights
            if (isinstance(weights, str | bytes) or not hasattr(weights, "__len__")
                    or len(weights) != NUM_CLASSES or not all(_number(v) for v in weights)
                    or any(v < 0 for v in weights) or not any(v > 0 for v in weights)):
                raise ConfigError(f"loss.class_weights must be null or {NUM_CLASSES} finite "
                                  f"non-negative numbers, not all zero, got {weights!r}")
            self.class_weights = tuple(float(v) for v in weights)
        if self.lambda_uncertainty < 0:
            raise ConfigError(f"loss.lambda_uncertainty must be >= 0, got "
                              f"{self.lambda_uncertainty}")
        for name in ("berhu_threshold", "lambda_smooth", "log_var_min", "log_var_max",
                     "depth_weight", "seg_weight", "lambda_uncertainty"):
            setattr(self, name, float(getattr(self, name)))


@dataclass
class LossResult:
    """total: the scalar to backpropagate. terms: detached scalars for logging, keys
    :data:`TERM_KEYS` in both modes (with kendall=False the weights are the fixed ones
    and the log-variances read 0)."""

    total: torch.Tensor
    terms: dict[str, torch.Tensor]

    def scalars(self) -> dict[str, float]:
        """Every term and ``total`` as Python floats (one host sync)."""
        values = {"total": self.total.detach(), **self.terms}
        stacked = torch.stack([v.reshape(()).float() for v in values.values()]).cpu().tolist()
        return dict(zip(values, stacked, strict=True))


class DistillObjective(nn.Module):
    """Eq. 4: ``0.5 e^{-s_d} berHu + e^{-s_s} CE + 0.5 s_d + 0.5 s_s + lambda_e smooth``,
    plus ``lambda_uncertainty`` times the heteroscedastic berHu of an uncertainty head when
    the output has ``log_b`` (its residuals detached: the depth head trains as without it).

    cfg: a :class:`LossConfig`, the ``loss`` config section (mapping), or None (defaults).
    The smoothness term uses the batch's ImageNet-normalised image for its edge weights.
    """

    def __init__(self, cfg: LossConfig | Mapping[str, Any] | None = None):
        super().__init__()
        self.cfg = to_dataclass(LossConfig, cfg, "loss")
        self.kendall = (KendallWeights(self.cfg.log_var_min, self.cfg.log_var_max)
                        if self.cfg.kendall else None)
        weights = self.cfg.class_weights
        self.register_buffer("class_weights",
                             None if weights is None else torch.tensor(weights), persistent=False)

    def forward(self, out: Any, batch: Mapping[str, Any]) -> LossResult:
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise KeyError(f"loss batch lacks {missing}: expected the dataset keys "
                           f"{list(BATCH_KEYS)} (distill.data.dataset)")
        depth, logits = out.depth, out.seg_logits
        per_pixel, count = berhu_per_pixel(depth, batch["target"], batch["target_mask"],
                                           self.cfg.berhu_threshold)
        l_depth = per_pixel.sum() / count.clamp_min(1.0)
        l_seg = segmentation_ce(logits, batch["seg"], self.class_weights)
        l_smooth = edge_aware_smoothness(depth, batch["image"])
        smooth = self.cfg.lambda_smooth * l_smooth
        if self.kendall is not None:
            total = self.kendall(l_depth, l_seg) + smooth
            w_depth, w_seg = self.kendall.weights()
            s_depth, s_seg = self.kendall.clamped()
        else:
            total = self.cfg.depth_weight * l_depth + self.cfg.seg_weight * l_seg + smooth
            w_depth, w_seg = l_depth.new_tensor(self.cfg.depth_weight), \
                l_depth.new_tensor(self.cfg.seg_weight)
            s_depth = s_seg = l_depth.new_zeros(())
        log_b = getattr(out, "log_b", None)   # a student with model.uncertainty
        l_unc = l_depth.new_zeros(())
        if log_b is not None:
            l_unc = heteroscedastic_berhu(per_pixel, log_b, batch["target_mask"], count)
            total = total + self.cfg.lambda_uncertainty * l_unc
        terms = {"berhu": l_depth, "ce": l_seg, "smooth": l_smooth, "uncertainty": l_unc,
                 "kendall_depth_weight": w_depth, "kendall_seg_weight": w_seg,
                 "log_var_depth": s_depth, "log_var_seg": s_seg}
        return LossResult(total, {k: v.detach() for k, v in terms.items()})

    def project_(self) -> None:
        """Keep the Kendall log-variances in range; call after every optimizer step
        (a no-op with kendall=False)."""
        if self.kendall is not None:
            self.kendall.project_()
