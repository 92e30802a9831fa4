"""Which ToF pixels to trust (paper eq. 2): confidence >= tau and d_min < d < d_max.

NaN, +-inf and negative depths are invalid whatever the confidence. Without a confidence
image (a camera that has none) only the range test applies; that fallback is reported by
:func:`valid_mask` so the pipeline can count it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ValidityConfig:
    tau: float = 0.5       # confidence threshold (conf == tau is valid)
    d_min: float = 0.05    # metres, exclusive
    d_max: float = 5.0     # metres, exclusive

    def __post_init__(self) -> None:
        if not 0.0 <= self.d_min < self.d_max:
            raise ValueError(f"validity: need 0 <= d_min < d_max, got {self.d_min}, {self.d_max}")
        if not 0.0 <= self.tau <= 1.0:
            raise ValueError(f"validity.tau must be in [0, 1], got {self.tau}")


def valid_mask(depth: np.ndarray, conf: np.ndarray | None, cfg: ValidityConfig
               ) -> tuple[np.ndarray, bool]:
    """(mask of trusted pixels, whether the confidence test was applied)."""
    d = np.asarray(depth, np.float32)
    with np.errstate(invalid="ignore"):
        ok = (d > cfg.d_min) & (d < cfg.d_max)   # False for NaN; +-inf fail the range
    if conf is None:
        return ok, False
    c = np.asarray(conf, np.float32)
    if c.shape != d.shape:
        raise ValueError(f"confidence {c.shape} and depth {d.shape} differ in size")
    with np.errstate(invalid="ignore"):
        ok &= c >= cfg.tau
    return ok, True
