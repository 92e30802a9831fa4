"""berHu (reverse Huber) depth loss on the hybrid target's valid pixels (paper eq. 4, L_d).

L1 on small residuals, quadratic on large ones, with the switch point set per batch from the
largest residual (Laina et al. 2016): ``c = threshold * max |r|`` over the valid pixels of
the whole batch, detached so that it acts as a constant.
"""

from __future__ import annotations

import torch

from distill.core.errors import InputError


def berhu_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
               threshold: float = 0.2) -> torch.Tensor:
    """Mean berHu loss over the valid pixels of the batch.

    pred, target: (B, 1, H, W) depth in metres; mask: same shape, True where the target
    exists (``target_mask``). With ``r = pred - target`` and ``c = threshold * max|r|``
    (detached): ``|r|`` where ``|r| <= c``, ``(r^2 + c^2) / (2c)`` elsewhere (the two agree
    in value and slope at ``|r| = c``). Target values outside the mask are never read, so
    they may hold anything (0, NaN).

    Degenerate batches give a finite zero that keeps the graph (its gradient is all zeros):
    no valid pixel, or ``c == 0`` (a perfect prediction). Computed in float32 and without a
    host sync (no boolean indexing), so it is cheap on a GPU.
    """
    per_pixel, count = berhu_per_pixel(pred, target, mask, threshold)
    return per_pixel.sum() / count.clamp_min(1.0)


def berhu_per_pixel(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                    threshold: float = 0.2) -> tuple[torch.Tensor, torch.Tensor]:
    """The per-pixel berHu values (0 outside ``mask``) and the valid-pixel count, as
    :func:`berhu_loss` averages them (its checks and its batch-wide ``c``)."""
    if not threshold > 0.0:
        raise InputError(f"berHu threshold must be > 0, got {threshold}")
    if pred.shape != target.shape or pred.shape != mask.shape:
        raise ValueError(f"berHu: pred {tuple(pred.shape)}, target {tuple(target.shape)} and "
                         f"mask {tuple(mask.shape)} must have the same shape (B, 1, H, W)")
    if pred.numel() == 0:
        zero = pred.float().sum() * 0.0
        return pred.float() * 0.0, zero
    mask = mask.to(torch.bool)
    zero = pred.new_zeros((), dtype=torch.float32)
    r = torch.where(mask, pred.float() - target.float(), zero)
    abs_r = r.abs()
    c = threshold * abs_r.detach().amax()
    denom = torch.where(c > 0, 2.0 * c, torch.ones_like(c))   # c == 0: no pixel is quadratic
    per_pixel = torch.where(abs_r <= c, abs_r, (r * r + c * c) / denom)
    return per_pixel, mask.sum().to(torch.float32)


def heteroscedastic_berhu(per_pixel: torch.Tensor, log_b: torch.Tensor, mask: torch.Tensor,
                          count: torch.Tensor, log_b_min: float = -7.0, log_b_max: float = 3.0
                          ) -> torch.Tensor:
    """The heteroscedastic (Laplace) form of berHu for an uncertainty head:
    ``mean(exp(-s) * rho + s)`` over the valid pixels, with ``rho`` the per-pixel berHu
    *detached* (the head learns the size of the depth head's errors without changing how the
    depth head is trained) and ``s = log b`` clamped to ``[log_b_min, log_b_max]``. Its
    minimiser is ``b = rho``: the expected berHu (for small residuals, |error|) in metres."""
    s = log_b.float().clamp(log_b_min, log_b_max)
    term = torch.exp(-s) * per_pixel.detach() + s
    return torch.where(mask.to(torch.bool), term, torch.zeros_like(term)).sum() \
        / count.clamp_min(1.0)
