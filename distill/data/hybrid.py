"""Hybrid depth targets: ToF validity, teacher-to-metric alignment and the target rule.

The paper's three equations as the training targets use them (the fits of eq. 1 and the
test of eq. 2 live in ``distill.core``, which the runtime imports too):

* eq. 1 (scale calibration): relative *depth* is made metric by ``s = median(d_ref / d_hat)``
  over valid reference pixels with ``d_hat > eps``. Relative *disparity* (Depth Anything V2
  relative models) is affine in inverse depth, so a scale alone is wrong there: we fit
  ``s * p + t ~ 1 / d_ref`` by closed-form weighted least squares and invert.
* eq. 2 (validity range check): a ToF pixel is valid when ``conf >= tau`` and
  ``d_min < d < d_max``; NaN, inf and non-positive depth are invalid.
* eq. 3 (hybrid target): ToF where valid, the aligned teacher elsewhere, else no target.

Too few valid reference pixels (below ``min_valid_fraction`` of the frame; the paper puts
the reliability boundary near 5 %) or a degenerate fit switch to the fallback rule named by
``HybridConfig.fallback``; the result then has ``ok=False`` and names the rule and the reason.
Nothing here returns NaN or inf: invalid depth is always 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from distill.core.errors import InputError
from distill.core.glass import GroundRays, glass_contact_depth
from distill.core.scale import affine_fit, median_scale
from distill.core.validity import ValidityConfig, in_range, valid_mask
from distill.data.framestore import TEACHER_KINDS, Frame

SOURCE_NONE, SOURCE_TOF, SOURCE_TEACHER = 0, 1, 2
"""Codes of the per-pixel target source map (``HybridTarget.source``)."""

FALLBACKS = ("skip_teacher", "last_scale", "global_scale")
WEIGHTINGS = ("confidence", "uniform")
MIN_DISPARITY = 1e-6
"""Fitted disparities at or below this (depth beyond 1e6 m) are invalid teacher pixels."""


@dataclass
class HybridConfig:
    """Target construction and alignment settings (``dataset.hybrid`` in the config).

    tau, d_min, d_max: eq. 2 on the measured depth (paper: 0.5, 0.05 m, 5 m).
    d_max_teacher: teacher pixels are used up to this depth (m). It is larger than
        ``d_max`` on purpose: the ToF range limit is a sensor property, and the teacher
        still gives useful far supervision (corridor ends) where the ToF returns nothing.
    gt_d_max: upper range limit when true depth stands in for ToF (NYU goes to 10 m).
    min_valid_fraction: fewer valid reference pixels (fraction of the frame) -> fallback.
    fallback: ``skip_teacher`` (no teacher pixels in the target), ``last_scale`` (reuse the
        previous good alignment passed by the caller) or ``global_scale`` (``global_scale``
        and ``global_shift`` below, a dataset-level fit supplied by the user).
    eps: eq. 1 excludes teacher values ``<= eps`` (degenerate predictions).
    disparity_weighting: ``confidence`` weights the disparity fit by ToF confidence,
        ``uniform`` weights every valid pixel equally.
    glass_contact: glass-aware targets: pixels the training labels call glass and the
        measurement missed take the depth where their ray meets the pane, from its floor
        line (:func:`glass_contact_target`, the runtime's glass rule), instead of the
        teacher's, which often looks through the pane. ``auto``: on for a store with labels
        (seg) and the camera's height, off (said once, in the log) for one without, which is
        what a route phase wants of a user's own recording.
    """

    tau: float = 0.5
    d_min: float = 0.05
    d_max: float = 5.0
    d_max_teacher: float = 10.0
    gt_d_max: float = 10.0
    min_valid_fraction: float = 0.05
    fallback: str = "skip_teacher"
    global_scale: float | None = None
    global_shift: float = 0.0
    eps: float = 1e-3
    disparity_weighting: str = "confidence"
    glass_contact: bool | str = False   # true | false | auto

    def __post_init__(self) -> None:
        if self.fallback not in FALLBACKS:
            raise InputError(f"hybrid.fallback must be one of {list(FALLBACKS)}, "
                             f"got {self.fallback!r}")
        if self.disparity_weighting not in WEIGHTINGS:
            raise InputError(f"hybrid.disparity_weighting must be one of {list(WEIGHTINGS)}, "
                             f"got {self.disparity_weighting!r}")
        if not 0 <= self.d_min < self.d_max:
            raise InputError(f"hybrid: need 0 <= d_min < d_max, got d_min={self.d_min}, "
                             f"d_max={self.d_max}")
        if self.d_max_teacher <= self.d_min or self.gt_d_max <= self.d_min:
            raise InputError(f"hybrid: d_max_teacher ({self.d_max_teacher}) and gt_d_max "
                             f"({self.gt_d_max}) must exceed d_min ({self.d_min})")
        if not 0 <= self.min_valid_fraction <= 1:
            raise InputError(f"hybrid.min_valid_fraction must be in [0, 1], "
                             f"got {self.min_valid_fraction}")
        if self.glass_contact not in (True, False, "auto"):
            raise InputError(f"hybrid.glass_contact must be true, false or auto, "
                             f"got {self.glass_contact!r}")
        if self.fallback == "global_scale" and not (self.global_scale and self.global_scale > 0):
            raise InputError("hybrid.fallback=global_scale needs hybrid.global_scale > 0 "
                             f"(the dataset-level scale), got {self.global_scale!r}")


@dataclass
class AlignResult:
    """A teacher map in metres and how it was obtained.

    metric: (H, W) float32 metres, 0 where invalid. scale, shift: the applied model
    (depth: ``scale * raw``; disparity: ``1 / (scale * raw + shift)``; 0, 0 when no model was
    applied). ok: the frame's own fit succeeded. rule: ``identity`` | ``median`` |
    ``lsq_disparity`` | ``skip_teacher`` | ``last_scale`` | ``global_scale``.
    reason: why a fallback was taken (``too_few_pixels``, ``degenerate_fit``,
    ``nonpositive_scale``; ``...; no_previous_scale`` when last_scale had nothing to reuse).
    n_valid / valid_fraction: reference pixels used by the fit (fraction of the frame).
    n_nonpositive: teacher pixels whose fitted disparity was <= 0 (set invalid).
    """

    metric: np.ndarray
    scale: float
    shift: float
    ok: bool
    rule: str
    n_valid: int
    valid_fraction: float
    kind: str = ""
    reason: str = ""
    n_nonpositive: int = 0


@dataclass
class HybridTarget:
    """depth (H, W) float32 metres (0 = no target), mask (H, W) bool, source (H, W) uint8."""

    depth: np.ndarray
    mask: np.ndarray
    source: np.ndarray


def tof_valid_mask(tof: np.ndarray, conf: np.ndarray | None, tau: float, d_min: float,
                   d_max: float) -> np.ndarray:
    """Eq. 2 (:func:`distill.core.validity.valid_mask`, the runtime's own test):
    ``conf >= tau`` and ``d_min < tof < d_max``; ``conf=None`` (a store without confidence,
    or true depth) passes the confidence test everywhere."""
    return valid_mask(tof, conf, ValidityConfig(tau, d_min, d_max))[0]


def _apply(raw: np.ndarray, kind: str, scale: float, shift: float,
           eps: float) -> tuple[np.ndarray, int]:
    """Metric depth from raw teacher output and a model; returns (metric, n_nonpositive)."""
    r = np.asarray(raw, np.float32)  # float16 on disk: float32 holds it exactly
    finite = np.isfinite(r)
    out = np.zeros(r.shape, np.float64)
    n_bad = 0
    if kind == "relative_disparity":
        disp = np.where(finite, scale * np.where(finite, r, np.float32(0)).astype(np.float64)
                        + shift, 0.0)
        good = finite & (disp > MIN_DISPARITY)
        n_bad = int(np.count_nonzero(finite & ~good))
        out[good] = 1.0 / disp[good]
    else:
        with np.errstate(invalid="ignore"):
            good = finite & (r > eps)
        out[good] = scale * r[good].astype(np.float64)
    out[~np.isfinite(out) | (out > np.finfo(np.float32).max)] = 0.0
    return out.astype(np.float32), n_bad


def align_teacher(raw: np.ndarray, kind: str, ref_depth: np.ndarray | None,
                  mask: np.ndarray | None, weights: np.ndarray | None = None,
                  cfg: HybridConfig | None = None,
                  prev: AlignResult | None = None) -> AlignResult:
    """Bring raw teacher output to metres against a reference depth (ToF or truth).

    ``mask`` selects the reference pixels (e.g. :func:`tof_valid_mask`); it is further
    restricted to finite, positive reference depth and finite teacher output (and teacher
    ``> eps`` for relative depth). ``weights`` (e.g. confidence, >= 0) weight the fit: a
    weighted median for relative depth, weighted least squares for disparity. ``prev`` is the
    previous good result, used only by the ``last_scale`` fallback.
    """
    cfg = cfg or HybridConfig()
    if kind not in TEACHER_KINDS:
        raise InputError(f"teacher kind must be one of {list(TEACHER_KINDS)}, got {kind!r}")
    p = np.asarray(raw, dtype=np.float64)
    total = max(p.size, 1)
    if ref_depth is None:
        sel = np.zeros(p.shape, bool)
        d = np.zeros(p.shape)
    else:
        d = np.asarray(ref_depth, dtype=np.float64)
        if d.shape != p.shape:
            raise InputError(f"reference depth has shape {d.shape}, teacher {p.shape}")
        with np.errstate(invalid="ignore"):
            sel = np.isfinite(d) & (d > 0) & np.isfinite(p)
        if mask is not None:
            m = np.asarray(mask, dtype=bool)
            if m.shape != p.shape:
                raise InputError(f"mask has shape {m.shape}, teacher {p.shape}")
            sel &= m
    w = None
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != p.shape:
            raise InputError(f"weights have shape {w.shape}, teacher {p.shape}")
        with np.errstate(invalid="ignore"):
            sel &= np.isfinite(w) & (w > 0)

    if kind == "metric_depth":
        n = int(np.count_nonzero(sel))
        metric, _ = _apply(p, kind, 1.0, 0.0, 0.0)
        return AlignResult(metric, 1.0, 0.0, True, "identity", n, n / total, kind)

    if kind == "relative_depth":
        sel &= p > cfg.eps
    n = int(np.count_nonzero(sel))
    frac = n / total
    if frac < cfg.min_valid_fraction or n == 0:
        return _fallback(p, kind, cfg, prev, n, frac, "too_few_pixels")

    pv, dv = p[sel], d[sel]
    wv = w[sel] if w is not None else None
    if kind == "relative_depth":
        scale, shift, rule = median_scale(dv, pv, wv), 0.0, "median"
    else:
        fit = affine_fit(pv, 1.0 / dv, wv)
        if fit is None:
            return _fallback(p, kind, cfg, prev, n, frac, "degenerate_fit")
        (scale, shift), rule = fit, "lsq_disparity"
    if not (np.isfinite(scale) and scale > 0 and np.isfinite(shift)):
        return _fallback(p, kind, cfg, prev, n, frac, "nonpositive_scale")
    metric, n_bad = _apply(p, kind, scale, shift, cfg.eps)
    return AlignResult(metric, scale, shift, True, rule, n, frac, kind, "", n_bad)


def _fallback(p: np.ndarray, kind: str, cfg: HybridConfig, prev: AlignResult | None, n: int,
              frac: float, reason: str) -> AlignResult:
    """The rule of ``cfg.fallback``; last_scale without a usable ``prev`` skips the teacher."""
    if cfg.fallback == "global_scale":
        shift = cfg.global_shift if kind == "relative_disparity" else 0.0
        metric, n_bad = _apply(p, kind, float(cfg.global_scale), shift, cfg.eps)
        return AlignResult(metric, float(cfg.global_scale), shift, False, "global_scale", n,
                           frac, kind, reason, n_bad)
    if cfg.fallback == "last_scale":
        usable = (prev is not None and np.isfinite(prev.scale) and prev.scale > 0
                  and prev.kind in ("", kind) and prev.rule != "skip_teacher")
        if usable:
            metric, n_bad = _apply(p, kind, prev.scale, prev.shift, cfg.eps)
            return AlignResult(metric, prev.scale, prev.shift, False, "last_scale", n, frac,
                               kind, reason, n_bad)
        reason += "; no_previous_scale"
    return AlignResult(np.zeros(p.shape, np.float32), 0.0, 0.0, False, "skip_teacher", n, frac,
                       kind, reason)


def hybrid_target(tof: np.ndarray, conf: np.ndarray | None, teacher_metric: np.ndarray | None,
                  cfg: HybridConfig | None = None) -> HybridTarget:
    """Eq. 3 with eq. 2's range check: measured depth where valid, else teacher, else none.

    Teacher pixels need to be finite and inside ``(d_min, d_max_teacher)``. With
    ``teacher_metric=None`` the target is the valid measured depth alone.
    """
    cfg = cfg or HybridConfig()
    d = np.asarray(tof, dtype=np.float32)
    valid = tof_valid_mask(d, conf, cfg.tau, cfg.d_min, cfg.d_max)
    depth = np.where(valid, d, np.float32(0)).astype(np.float32)
    source = np.where(valid, SOURCE_TOF, SOURCE_NONE).astype(np.uint8)
    if teacher_metric is not None:
        t = np.asarray(teacher_metric, dtype=np.float32)
        if t.shape != d.shape:
            raise InputError(f"teacher has shape {t.shape}, measured depth {d.shape}")
        use = ~valid & in_range(t, cfg.d_min, cfg.d_max_teacher)
        depth[use] = t[use]
        source[use] = SOURCE_TEACHER
    return HybridTarget(depth, source != SOURCE_NONE, source)


def measured_depth(frame: Frame, cfg: HybridConfig
                   ) -> tuple[np.ndarray | None, np.ndarray | None, HybridConfig]:
    """The depth that anchors the target: ToF (with its confidence), else truth.

    Returns (depth, conf, cfg) where cfg's ``d_max`` is ``gt_d_max`` when truth stands in.
    A store with ToF but no confidence passes the confidence test everywhere (conf None).
    """
    if frame.tof is not None:
        return frame.tof, frame.conf, cfg
    if frame.gt is not None:
        return frame.gt, None, replace(cfg, d_max=cfg.gt_d_max)
    return None, None, cfg


def build_target(frame: Frame, teacher_kind: str | None, cfg: HybridConfig | None = None,
                 prev: AlignResult | None = None) -> tuple[HybridTarget, AlignResult | None]:
    """Hybrid target of a frame: align its teacher (if any) to its measured depth, then eq. 3.

    The measured depth is the ToF, else the true depth (NYU-style stores), else nothing
    (then only a metric teacher can give targets). Returns (target, alignment or None).
    """
    cfg = cfg or HybridConfig()
    depth, conf, dcfg = measured_depth(frame, cfg)
    hw = frame.rgb.shape[:2] if frame.rgb is not None else None
    if depth is None:
        if frame.teacher is None and hw is None:
            raise InputError(f"{frame.ref}: frame has no rgb, depth or teacher to size a target")
        depth = np.zeros(frame.teacher.shape if frame.teacher is not None else hw, np.float32)
    mask = tof_valid_mask(depth, conf, dcfg.tau, dcfg.d_min, dcfg.d_max)
    align = None
    if frame.teacher is not None and teacher_kind is not None:
        weights = None
        if teacher_kind == "relative_disparity" and cfg.disparity_weighting == "confidence":
            weights = conf
        align = align_teacher(frame.teacher, teacher_kind, depth, mask, weights, cfg, prev)
    target = hybrid_target(depth, conf, align.metric if align is not None else None, dcfg)
    return target, align


def glass_contact_target(target: HybridTarget, labels: np.ndarray, ground: GroundRays,
                         cfg: HybridConfig) -> int:
    """Glass-aware targets, in place: pixels labelled glass without a valid measurement
    take the depth at which their ray meets the pane, the vertical plane through the pane's
    floor line (:func:`distill.core.glass.glass_contact_depth`, the runtime's rule), up to
    ``d_max_teacher``; they count as teacher pixels. Columns whose floor line is hidden keep
    what they had. Returns the number of pixels replaced."""
    lab = np.asarray(labels)
    if lab.shape != target.depth.shape:
        raise InputError(f"labels have shape {lab.shape}, the target {target.depth.shape}")
    got = glass_contact_depth(lab, ground, target.source != SOURCE_TOF, cfg.d_max_teacher)
    if got is None:
        return 0
    depth, mask = got
    mask &= in_range(depth, cfg.d_min, cfg.d_max_teacher)
    target.depth[mask] = depth[mask]
    target.source[mask] = SOURCE_TEACHER
    target.mask[mask] = True
    return int(np.count_nonzero(mask))
