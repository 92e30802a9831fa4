"""Segmentation cross-entropy (paper eq. 4, L_s) with ignored pixels and class weights."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F

from distill.core.classes import IGNORE_INDEX
from distill.core.errors import InputError


def segmentation_ce(logits: torch.Tensor, labels: torch.Tensor,
                    class_weights: torch.Tensor | Sequence[float] | None = None,
                    ignore_index: int = IGNORE_INDEX) -> torch.Tensor:
    """Mean cross-entropy over the labelled pixels.

    logits: (B, C, H, W); labels: (B, H, W) (or (B, 1, H, W)) integer class ids, with
    ``ignore_index`` (255) for unlabelled pixels. class_weights: None or C non-negative
    weights; the mean is then weighted as in ``F.cross_entropy``:
    ``sum_i w[y_i] * l_i / sum_i w[y_i]``.

    A batch without a labelled pixel (e.g. depth-only data, labels all 255) gives a finite
    zero that keeps the graph, not ``F.cross_entropy``'s NaN. A label that is neither a
    class id nor ``ignore_index`` raises ValueError (this check costs one host sync).
    """
    if logits.dim() != 4:
        raise ValueError(f"segmentation logits must be (B, C, H, W), got {tuple(logits.shape)}")
    if labels.dim() == 4 and labels.shape[1] == 1:
        labels = labels[:, 0]
    b, n_classes, h, w = logits.shape
    if tuple(labels.shape) != (b, h, w):
        raise ValueError(f"segmentation labels {tuple(labels.shape)} do not match logits "
                         f"{tuple(logits.shape)}: expected ({b}, {h}, {w})")
    if labels.is_floating_point() or labels.dtype == torch.bool:
        raise ValueError(f"segmentation labels must be integer class ids, got {labels.dtype}")
    labels = labels.long()
    ignored = labels == ignore_index
    bad = ~ignored & ((labels < 0) | (labels >= n_classes))
    if bool(bad.any()):
        values = sorted({int(v) for v in labels[bad].unique()[:5]})
        raise InputError(f"segmentation labels hold {int(bad.sum())} pixels outside "
                         f"[0, {n_classes}) that are not ignore_index {ignore_index}: {values}")
    weight = None
    if class_weights is not None:
        weight = torch.as_tensor(class_weights, dtype=torch.float32, device=logits.device)
        if weight.shape != (n_classes,):
            raise InputError(f"class_weights has shape {tuple(weight.shape)}, expected "
                             f"({n_classes},) for {n_classes} logit channels")
    per_pixel = F.cross_entropy(logits.float(), labels, weight=weight,
                                ignore_index=ignore_index, reduction="none")
    valid = ~ignored
    if weight is None:
        denom = valid.sum().to(torch.float32)
    else:
        denom = torch.where(valid, weight[labels.clamp(0, n_classes - 1)], 0.0).sum()
    return per_pixel.sum() / torch.where(denom > 0, denom, torch.ones_like(denom))
