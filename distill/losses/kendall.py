"""Clamped Kendall uncertainty weighting of the depth and segmentation losses (paper eq. 4).

``L = 0.5 e^{-s_d} L_d + e^{-s_s} L_s + 0.5 s_d + 0.5 s_s`` with learnable log-variances
``s_d = log sigma_d^2`` and ``s_s = log sigma_s^2`` (Kendall et al. 2018), kept within
``[log_var_min, log_var_max]`` so that neither task's weight runs away (a near-perfect task
would otherwise drive its ``s`` to minus infinity).

How the clamp acts (two parts, use both):

* **Forward**: the value used is always ``clamp(s, lo, hi)``. Its gradient with respect to
  the stored parameter is 1 on the closed range ``lo <= s <= hi`` (boundaries included) and
  0 strictly outside it; no straight-through gradient is passed outside. Note that plain
  ``torch.clamp`` would also give 0 *at* the boundary, so a parameter sitting exactly on
  ``lo`` or ``hi`` could never move back inside; the closed range avoids that.
* **Projection**: :meth:`KendallWeights.project_` clamps the stored parameters in place.
  The trainer calls it after every ``optimizer.step()``, so the stored value never leaves
  the range (projected gradient descent): at a boundary, a gradient pointing outward moves
  the parameter out and the projection puts it back; one pointing inward moves it inside.

Without ``project_`` a parameter that an optimizer step pushed outside the range is frozen
there (zero gradient), although its value is still clamped in the loss. The log-variances
should get no weight decay.
"""

from __future__ import annotations

import torch
from torch import nn

from distill.core.errors import InputError


def _closed_clamp(s: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    """clamp(s, lo, hi) whose gradient is 1 on [lo, hi] (boundaries included), 0 outside."""
    inside = (s >= lo) & (s <= hi)
    return torch.where(inside, s, s.detach().clamp(lo, hi))


class KendallWeights(nn.Module):
    """The two learnable log-variances of eq. 4 and the weighted sum they define.

    log_var_min, log_var_max: the clamp range (paper: [-2, 2]). init: the initial log
    variance of both tasks (0: weights 0.5 and 1), clamped into the range.
    """

    def __init__(self, log_var_min: float = -2.0, log_var_max: float = 2.0, init: float = 0.0):
        super().__init__()
        if not log_var_min < log_var_max:
            raise InputError(f"log_var_min ({log_var_min}) must be < log_var_max ({log_var_max})")
        self.log_var_min = float(log_var_min)
        self.log_var_max = float(log_var_max)
        start = min(max(float(init), self.log_var_min), self.log_var_max)
        self.log_var_depth = nn.Parameter(torch.tensor(start))
        self.log_var_seg = nn.Parameter(torch.tensor(start))

    def clamped(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(s_d, s_s) as used in the loss: clamped to the range (see the module docstring)."""
        lo, hi = self.log_var_min, self.log_var_max
        return _closed_clamp(self.log_var_depth, lo, hi), _closed_clamp(self.log_var_seg, lo, hi)

    def weights(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Effective task weights (0.5 e^{-s_d}, e^{-s_s}) from the clamped log-variances."""
        s_d, s_s = self.clamped()
        return 0.5 * torch.exp(-s_d), torch.exp(-s_s)

    def forward(self, loss_depth: torch.Tensor, loss_seg: torch.Tensor) -> torch.Tensor:
        """``0.5 e^{-s_d} L_d + e^{-s_s} L_s + 0.5 s_d + 0.5 s_s`` (may be negative)."""
        s_d, s_s = self.clamped()
        return (0.5 * torch.exp(-s_d) * loss_depth + torch.exp(-s_s) * loss_seg
                + 0.5 * s_d + 0.5 * s_s)

    @torch.no_grad()
    def project_(self) -> None:
        """Clamp the stored log-variances into the range in place (call after each step)."""
        self.log_var_depth.clamp_(self.log_var_min, self.log_var_max)
        self.log_var_seg.clamp_(self.log_var_min, self.log_var_max)

    def extra_repr(self) -> str:
        return f"log_var_min={self.log_var_min}, log_var_max={self.log_var_max}"
