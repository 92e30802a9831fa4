"""Scale calibration, the bootstrap: learned depth gets its metric scale every frame from the
ToF camera's own surviving pixels.

Rules (``CalibrationConfig.rule``):

- ``median`` (paper eq. 1): ``s = median(tof / pred)`` over valid ToF pixels with
  ``pred > eps``; depth = ``s * pred``. For a disparity model ``pred`` is first inverted
  (the shift is taken as zero).
- ``lsq``: scale and shift by least squares: ``tof ~ s * pred + t`` for depth models, in
  disparity space ``1 / tof ~ s * pred + t`` for disparity models.
- ``robust``: like ``median`` / ``lsq`` but iteratively reweighted with Tukey's biweight
  (a redescending weight: residuals beyond ``tukey_c`` robust standard deviations get
  weight 0), in log-depth for the scale-only fit and in disparity for the affine fit,
  starting from the median / least-squares fit. A minority of wrong ToF returns (multipath
  at corners, the surface behind glass) then cannot pull the scale.

At most ``max_samples`` pixels are used, taken on a regular stride over the valid ones (the
paper notes that tens of thousands of pixels give a stable median), which bounds the cost
on a 640x576 frame.

A **metric** model (our students: trained on metric hybrid targets) needs no scale, only a
check. ``metric_policy`` says what the ToF does to it:

- ``median``: the rules above, filtered over time (the ToF's scale is applied);
- ``bounded``: the same filtered scale, but the applied correction is clamped to
  ``1 +- max_correction``: a consistent disagreement with the ToF corrects the model a
  little, a biased median (students put near objects, where the ToF is valid, at 2-3x
  their depth) cannot shrink everything else;
- ``none``: scale 1 whatever the ToF says (its fit is still reported as ``raw_scale``), and
  learned depth stays usable when the ToF sees nothing at all.

Relative models always use the rule (eq. 1 for relative depth): they have no scale of their
own.

Over time (:class:`ScaleCalibrator`): an exponential filter on log-scale with outlier
gating (a jump larger than ``gate_ratio`` is rejected, counted, and accepted only after
``gate_patience`` frames in a row agree on it). Below ``min_coverage`` valid pixels the last
good scale is held for ``max_hold_s`` seconds (health ``held``), then learned depth is
dropped (health ``lost``) until coverage returns. Every estimate says which rule produced
it and how healthy it is. The filter and the gate assume that the model's own scale is
stable from frame to frame (a metric student); a relative model whose scale changes every
frame (Depth Anything) wants ``smoothing=1`` and ``gate_ratio=None``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from distill.core.errors import InputError
from distill.core.scale import affine_fit, median_scale

RULES = ("median", "lsq", "robust")
KINDS = ("metric_depth", "relative_depth", "relative_disparity")
METRIC_POLICIES = ("median", "bounded", "none")


@dataclass
class CalibrationConfig:
    rule: str = "median"
    kind: str = "metric_depth"        # the depth model's output kind
    eps: float = 1e-3                 # predictions <= eps are not used (eq. 1)
    max_samples: int = 20000
    min_coverage: float = 0.05        # valid ToF fraction below which the scale is held
    max_hold_s: float = 1.0
    smoothing: float = 0.3            # weight of the new frame's log-scale (1 = no filter)
    gate_ratio: float | None = 1.5    # a scale jump beyond this factor is an outlier (None: off)
    gate_patience: int = 5            # outliers in a row that become the new scale
    tukey_c: float = 4.685            # robust rule: biweight cut-off in robust std units
    iterations: int = 10
    metric_policy: str = "bounded"    # a metric model: median | bounded | none (see above)
    max_correction: float = 0.1       # bounded: the applied scale stays within 1 +- this

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise InputError(f"calibration.rule: one of {RULES}, got {self.rule!r}")
        if self.kind not in KINDS:
            raise InputError(f"calibration.kind: one of {KINDS}, got {self.kind!r}")
        if not 0.0 < self.smoothing <= 1.0:
            raise InputError(f"calibration.smoothing must be in (0, 1], got {self.smoothing}")
        if self.gate_ratio is not None and not self.gate_ratio > 1.0:
            raise InputError(f"calibration.gate_ratio must be > 1, got {self.gate_ratio}")
        if self.max_samples < 16:
            raise InputError(f"calibration.max_samples must be >= 16, got {self.max_samples}")
        if self.metric_policy not in METRIC_POLICIES:
            raise InputError(f"calibration.metric_policy: one of {METRIC_POLICIES}, got "
                             f"{self.metric_policy!r}")
        if not 0.0 < self.max_correction < 1.0:
            raise InputError(f"calibration.max_correction must be in (0, 1), got "
                             f"{self.max_correction}")


@dataclass
class ScaleEstimate:
    """The scale in use for one frame and how it came about."""

    scale: float | None           # None: no usable scale (learned depth is not fused)
    shift: float = 0.0
    rule: str = "none"            # median | lsq | robust | held | none
    health: str = "cold"          # ok | gated | held | lost | cold | trusted (a metric
                                  # model at scale 1: metric_policy none or bounded)
    coverage: float = 0.0         # valid ToF fraction of the frame
    samples: int = 0              # pixels used for the fit
    raw_scale: float | None = None  # this frame's own fit before filtering/gating
    age_s: float = 0.0            # time since the scale was last fitted on good coverage
    affine: bool = False          # scale and shift (lsq, robust disparity) or scale only
    counts: dict[str, int] = field(default_factory=dict)


def _samples(tof: np.ndarray, pred: np.ndarray, valid: np.ndarray, cfg: CalibrationConfig
             ) -> tuple[np.ndarray, np.ndarray]:
    """(tof, pred) at up to max_samples valid pixels with a usable prediction."""
    idx = np.flatnonzero(valid)
    if len(idx) > cfg.max_samples:
        idx = idx[:: int(math.ceil(len(idx) / cfg.max_samples))]
    t = tof.reshape(-1)[idx].astype(np.float64)
    p = pred.reshape(-1)[idx].astype(np.float64)
    keep = np.isfinite(p) & (p > cfg.eps)
    return t[keep], p[keep]


def _tukey_weights(r: np.ndarray, c: float) -> np.ndarray:
    """Biweight of residuals ``r``, scaled by their robust standard deviation (MAD)."""
    sigma = 1.4826 * float(np.median(np.abs(r - np.median(r)))) + 1e-9
    u = r / (c * sigma)
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def is_affine(cfg: CalibrationConfig) -> bool:
    """Whether the rule fits a shift too (lsq; robust for disparity models)."""
    return cfg.rule == "lsq" or (cfg.rule == "robust" and cfg.kind == "relative_disparity")


def fit_scale(tof: np.ndarray, pred: np.ndarray, valid: np.ndarray, cfg: CalibrationConfig
              ) -> tuple[float, float, int] | None:
    """One frame's (scale, shift, samples), or None when the fit is impossible."""
    t, p = _samples(tof, pred, valid, cfg)
    if len(t) < 16:
        return None
    if not is_affine(cfg):
        depthlike = 1.0 / p if cfg.kind == "relative_disparity" else p
        if cfg.rule == "median":
            s = median_scale(t, depthlike)
        else:  # robust, scale only: IRLS on log ratios
            r = np.log(t) - np.log(depthlike)
            m = float(np.median(r))
            for _ in range(cfg.iterations):
                w = _tukey_weights(r - m, cfg.tukey_c)
                if w.sum() <= 0:
                    break
                m = float(np.sum(w * r) / np.sum(w))
            s = math.exp(m)
        return (s, 0.0, len(t)) if np.isfinite(s) and s > 0 else None
    # affine: depth models fit depth, disparity models fit inverse depth
    y = 1.0 / t if cfg.kind == "relative_disparity" else t
    w = np.ones_like(p)
    s = sh = float("nan")
    for it in range(cfg.iterations if cfg.rule == "robust" else 1):
        fit = affine_fit(p, y, w)
        if fit is None:
            return None
        s, sh = fit
        if cfg.rule == "robust" and it + 1 < cfg.iterations:
            w = _tukey_weights(y - (s * p + sh), cfg.tukey_c)
            if w.sum() <= 0:
                break
    if not (np.isfinite(s) and s > 0 and np.isfinite(sh)):
        return None
    return s, sh, len(t)


def apply_scale(pred: np.ndarray, est: ScaleEstimate, kind: str) -> np.ndarray:
    """Metric depth from a prediction and an estimate; 0 where it gives none."""
    if est.scale is None:
        return np.zeros(pred.shape, np.float32)
    p = np.asarray(pred, np.float32)
    s, t = np.float32(est.scale), np.float32(est.shift)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == "relative_disparity":
            out = 1.0 / (s * p + t) if est.affine else s / p
        else:
            out = s * p + t
    out = np.where(np.isfinite(out) & (out > 0), out, 0.0)
    return out.astype(np.float32)


class ScaleCalibrator:
    """Per-frame fit, temporal filter with gating, and the hold-then-drop rule."""

    def __init__(self, cfg: CalibrationConfig | None = None):
        self.cfg = cfg or CalibrationConfig()
        self.log_scale: float | None = None
        self.shift = 0.0
        self.last_good_t: float | None = None
        self.rejected_in_row = 0
        self.counts = {"frames": 0, "fits": 0, "gated": 0, "held": 0, "lost": 0,
                       "failed_fits": 0, "low_coverage": 0, "below_eps": 0}

    def update(self, tof: np.ndarray, pred: np.ndarray, valid: np.ndarray, stamp_s: float
               ) -> ScaleEstimate:
        est = self._update(tof, pred, valid, stamp_s)
        cfg = self.cfg
        if cfg.kind != "metric_depth" or cfg.metric_policy == "median":
            return est
        if cfg.metric_policy == "none" or est.scale is None:
            # trusted as metric (bounded: before any fit, or once the ToF is lost); the
            # ToF's own fit is still reported as raw_scale
            return replace(est, scale=1.0, shift=0.0, rule="none", health="trusted")
        b = cfg.max_correction
        return replace(est, scale=float(min(max(est.scale, 1.0 - b), 1.0 + b)), shift=0.0)

    def _update(self, tof: np.ndarray, pred: np.ndarray, valid: np.ndarray, stamp_s: float
                ) -> ScaleEstimate:
        cfg = self.cfg
        self.counts["frames"] += 1
        coverage = float(valid.mean()) if valid.size else 0.0
        fit = fit_scale(tof, pred, valid, cfg) if coverage >= cfg.min_coverage else None
        if coverage < cfg.min_coverage:
            self.counts["low_coverage"] += 1
        elif fit is None:
            self.counts["failed_fits"] += 1
            p = pred[valid]
            if not np.any(np.isfinite(p) & (p > cfg.eps)):   # the model's output, not the ToF
                self.counts["below_eps"] += 1
        if fit is None:
            return self._hold(coverage, stamp_s)
        s, sh, n = fit
        self.counts["fits"] += 1
        if self.log_scale is None:
            self.log_scale, self.shift = math.log(s), sh
        elif cfg.gate_ratio is not None and \
                abs(math.log(s) - self.log_scale) > math.log(cfg.gate_ratio):
            self.rejected_in_row += 1
            self.counts["gated"] += 1
            if self.rejected_in_row < cfg.gate_patience:
                return self._estimate(cfg.rule, "gated", coverage, n, s, stamp_s)
            self.log_scale, self.shift = math.log(s), sh   # a persistent change: accept it
        else:
            a = cfg.smoothing
            self.log_scale = (1 - a) * self.log_scale + a * math.log(s)
            self.shift = (1 - a) * self.shift + a * sh
        self.rejected_in_row = 0
        self.last_good_t = stamp_s
        return self._estimate(cfg.rule, "ok", coverage, n, s, stamp_s)

    def _estimate(self, rule: str, health: str, coverage: float, n: int, raw: float | None,
                  stamp_s: float) -> ScaleEstimate:
        age = 0.0 if self.last_good_t is None else max(stamp_s - self.last_good_t, 0.0)
        return ScaleEstimate(math.exp(self.log_scale) if self.log_scale is not None else None,
                             self.shift, rule, health, coverage, n, raw, age,
                             is_affine(self.cfg), dict(self.counts))

    def _hold(self, coverage: float, stamp_s: float) -> ScaleEstimate:
        if self.log_scale is None or self.last_good_t is None:
            return ScaleEstimate(None, 0.0, "none", "cold", coverage, 0, None, 0.0,
                                 counts=dict(self.counts))
        age = stamp_s - self.last_good_t
        if age <= self.cfg.max_hold_s:
            self.counts["held"] += 1
            return self._estimate("held", "held", coverage, 0, None, stamp_s)
        self.counts["lost"] += 1
        return ScaleEstimate(None, 0.0, "none", "lost", coverage, 0, None, age,
                             counts=dict(self.counts))
