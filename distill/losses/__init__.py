"""Distillation losses (paper eq. 4): berHu, segmentation CE, edge-aware smoothness and the
clamped Kendall weighting that combines them. Pure torch: no trainer knowledge."""

from __future__ import annotations

from distill.losses.berhu import berhu_loss
from distill.losses.kendall import KendallWeights
from distill.losses.objective import DistillObjective, LossConfig, LossResult
from distill.losses.segmentation import segmentation_ce
from distill.losses.smoothness import edge_aware_smoothness

__all__ = ["DistillObjective", "KendallWeights", "LossConfig", "LossResult", "berhu_loss",
           "edge_aware_smoothness", "segmentation_ce"]
