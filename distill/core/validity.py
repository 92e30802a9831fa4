"""Which depth pixels to trust (paper eq. 2): confidence >= tau and d_min < d < d_max.

Both ends of the range are exclusive (exactly ``d_max`` is invalid), NaN, +-inf and negative
depths are invalid whatever the confidence. Without a confidence image (a camera that has
none, or true depth standing in for the ToF) only the range test applies; :func:`valid_mask`
says whether the confidence test was applied, so the runtime can count the fallback. The
training targets (``distill.data.hybrid``), the invalidity statistics (``distill.data.depth``)
and the runtime all use these two functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.core.errors import InputError


@dataclass
class ValidityConfig:
    tau: float = 0.5       # confidence threshold (conf == tau is valid)
    d_min: float = 0.05    # metres, exclusive
    d_max: float = 5.0     # metres, exclusive

    def __post_init__(self) -> None:
        if not 0.0 <= self.d_min < self.d_max:
            raise InputError(f"validity: need 0 <= d_min < d_max, got {self.d_min}, {self.d_max}")
        if not 0.0 <= self.tau <= 1.0:
            raise InputError(f"validity.tau must be in [0, 1], got {self.tau}")


def clean_depth(depth: np.ndarray) -> np.ndarray:
    """float32 metres with NaN, +-inf and values <= 0 set to 0: the convention of every
    stage (0 = no depth)."""
    d = np.asarray(depth, dtype=np.float32)
    return np.where(np.isfinite(d) & (d > 0), d, np.float32(0)).astype(np.float32)


def in_range(depth: np.ndarray, d_min: float, d_max: float) -> np.ndarray:
    """``d_min < depth < d_max`` (False for NaN; +-inf fail the range)."""
    d = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return (d > d_min) & (d < d_max)


def valid_mask(depth: np.ndarray, conf: np.ndarray | None, cfg: ValidityConfig
               ) -> tuple[np.ndarray, bool]:
    """(mask of trusted pixels, whether the confidence test was applied).

    ``tau`` is compared in the confidence image's own floating precision (float64 for an
    integer image), so ``conf == tau`` stays valid whatever the dtype."""
    ok = in_range(depth, cfg.d_min, cfg.d_max)
    if conf is None:
        return ok, False
    c = np.asarray(conf)
    if c.shape != ok.shape:
        raise InputError(f"confidence {c.shape} and depth {ok.shape} differ in size")
    dtype = c.dtype if np.issubdtype(c.dtype, np.floating) else np.float64
    with np.errstate(invalid="ignore"):
        ok &= c.astype(dtype, copy=False) >= np.asarray(cfg.tau, dtype=dtype)
    return ok, True
