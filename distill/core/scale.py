"""Scale alignment of a relative model to measured depth (paper eq. 1), the fits alone.

- :func:`median_scale`: relative *depth* is made metric by ``s = median(d_ref / d_hat)``
  over the valid reference pixels (optionally a weighted median);
- :func:`affine_fit`: relative *disparity* is affine in inverse depth, so a scale alone is
  wrong there: ``s * p + t ~ 1 / d_ref`` by closed-form weighted least squares (the runtime
  also fits depth-like models this way for its ``lsq`` and ``robust`` rules).

Which pixels enter (eq. 2's validity, ``d_hat > eps``) and what happens when a fit fails are
the callers' rules: the training targets (``distill.data.hybrid.align_teacher``) and the
runtime's calibrator (``distill.runtime.calibrate.fit_scale``) pass their samples here, so
the two cannot fit differently.
"""

from __future__ import annotations

import numpy as np


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    """Smallest x with at least half the total weight at or below it."""
    order = np.argsort(x, kind="stable")
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])


def median_scale(ref: np.ndarray, pred: np.ndarray, weights: np.ndarray | None = None
                 ) -> float:
    """Eq. 1: ``median(ref / pred)`` over the given samples (weighted with ``weights``)."""
    ratio = np.asarray(ref, np.float64) / np.asarray(pred, np.float64)
    return float(np.median(ratio)) if weights is None else weighted_median(ratio, weights)


def affine_fit(x: np.ndarray, y: np.ndarray, w: np.ndarray | None = None
               ) -> tuple[float, float] | None:
    """``(s, t)`` minimising ``sum w (s x + t - y)^2``, or None when ``x`` has (almost) no
    spread: a variance below ``1e-12 * mean(x)^2`` leaves the slope undetermined."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    w = np.ones_like(x) if w is None else np.asarray(w, np.float64)
    sw = w.sum()
    if not sw > 0:
        return None
    xm, ym = (w * x).sum() / sw, (w * y).sum() / sw
    var = (w * (x - xm) ** 2).sum() / sw
    if not var > 1e-12 * max(xm * xm, 1e-12):
        return None
    s = float((w * (x - xm) * (y - ym)).sum() / sw / var)
    return s, float(ym - s * xm)
