"""Simulated time-of-flight depth camera (Femto Bolt-like), registered to the RGB camera.

A physical failure model, not a renderer: every pixel gets the IR amplitude the sensor would
receive and is dropped (depth 0) for the reason a real continuous-wave ToF camera drops it.

Amplitude (in units of a white fronto-parallel target at 1 m on the optical axis)::

    A = gain * illum(u, v) * ir_albedo * (1 - specular) * cos(incidence)^cos_power / range^2

so dark materials and polished floors at grazing angles fall below ``amplitude_threshold``.
Glass returns the surface behind it, attenuated by ``(T_ir * (1 - Fresnel))^2`` with
``T_ir = transmission * glass_ir_transmission``, or nothing when that is too weak; the
mirror-like return of glass and polished surfaces seen near normal incidence
(``specular_gain * specular * cos^shininess / range^2``) saturates the pixel. Pixels on depth
discontinuities (a large second difference of 1/z, which is zero on any plane, grazing
floors included) mix foreground and background (flying pixels); a filter removes some.
Range noise is Gaussian along the ray, ``sigma = range_noise * range / sqrt(A / amplitude_ref)``
bounded to [range_noise_min, range_noise_max]; amplitude noise is multiplicative per pixel and
per frame, so pixels near the threshold flicker between frames.

Confidence (the Femto Bolt has no confidence stream; IR amplitude is the usual proxy) is a
log-amplitude ramp, monotone in amplitude and 0 on invalid pixels::

    conf = clip(log(A / conf_amplitude_low) / log(conf_amplitude_high / conf_amplitude_low), 0, 1)

so conf = 0.5 at A = sqrt(conf_amplitude_low * conf_amplitude_high) (0.014 by default). With
``conf_amplitude_low`` below ``amplitude_threshold`` a valid pixel near the threshold keeps
a small, non-zero confidence (< 0.5), as a real sensor's weak returns do.

Invalid-cause codes (``TofResult.reason``; the first cause that applies, in this order):

====  ==================  =====================================================
code  name                cause
====  ==================  =====================================================
0     valid               depth reported
4     outside_mask        outside the illumination / field-of-view mask
8     no_surface          the ray hits nothing
5     glass_no_return     glass with nothing behind it, or its return too weak
3     below_min_range     measured z-depth below ``min_range``
2     beyond_max_range    measured z-depth beyond ``max_range``
6     saturated           specular (or very close) return saturates the pixel
1     low_amplitude       IR amplitude below ``amplitude_threshold``
7     flying_pixel        mixed pixel at a depth edge, removed by the filter
====  ==================  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from distill.core.errors import InputError
from distill.data.depth import invalid_fraction  # noqa: F401  (re-exported for callers)
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.surface import View

VALID = 0
LOW_AMPLITUDE = 1
BEYOND_MAX_RANGE = 2
BELOW_MIN_RANGE = 3
OUTSIDE_MASK = 4
GLASS_NO_RETURN = 5
SATURATED = 6
FLYING_PIXEL = 7
NO_SURFACE = 8

REASON_NAMES: tuple[str, ...] = (
    "valid", "low_amplitude", "beyond_max_range", "below_min_range", "outside_mask",
    "glass_no_return", "saturated", "flying_pixel", "no_surface",
)


@dataclass
class TofConfig:
    """Every constant of the ToF model (``conf/tof/femto_bolt.yaml`` holds the same values)."""

    gain: float = 1.0  # amplitude of a white fronto-parallel target at 1 m on axis
    cos_power: float = 1.0  # exponent p of cos(incidence) in the diffuse return
    amplitude_threshold: float = 0.008  # below: low amplitude -> invalid
    amplitude_ref: float = 1.0  # amplitude at which the range noise equals range_noise * range
    saturation_amplitude: float = 6.0  # diffuse + specular return above: saturated -> invalid
    specular_gain: float = 50.0  # mirror return relative to a diffuse one (emitter image)
    specular_lobe: float = 0.2  # multiplies the material shininess for the mirror lobe
    min_range: float = 0.25  # metres, z-depth
    max_range: float = 5.0  # metres, z-depth
    mask_shape: str = "ellipse"  # ellipse | hexagon | none (illumination / FOV mask)
    mask_half_width: float = 1.2  # mask half axes in normalised image coords (edges = +-1)
    mask_half_height: float = 1.25
    illum_falloff: float = 0.6  # illum = exp(-illum_falloff * rho^2), rho = 1 on the mask edge
    glass_ir_transmission: float = 0.45  # IR transmission of glass relative to its visible one
    glass_fresnel_f0: float = 0.04  # normal-incidence reflectance (Schlick) of glass
    amplitude_noise: float = 0.12  # per-pixel log-normal std of the amplitude (flicker)
    amplitude_frame_jitter: float = 0.03  # per-frame log-normal std of the whole amplitude
    range_noise: float = 0.0015  # k in sigma = k * range / sqrt(A / amplitude_ref)
    range_noise_min: float = 0.0005  # metres
    range_noise_max: float = 0.08  # metres
    edge_jump: float = 0.1  # relative 2nd difference of 1/z along a row/column: a depth edge
    mixed_prob: float = 0.6  # probability an edge pixel mixes foreground and background
    flying_removal_prob: float = 0.5  # probability the flying-pixel filter drops a mixed pixel
    conf_amplitude_low: float = 0.004  # amplitude of confidence 0
    conf_amplitude_high: float = 0.05  # amplitude of confidence 1


@dataclass
class TofResult:
    depth: np.ndarray  # (H, W) float32 z-depth, metres, 0 = invalid
    conf: np.ndarray  # (H, W) float32 in [0, 1], 0 on invalid pixels
    amplitude: np.ndarray  # (H, W) float32 measured IR amplitude (0 where no light returns)
    reason: np.ndarray  # (H, W) uint8 cause code (module docstring), 0 = valid


def _check(cfg: TofConfig) -> None:
    """Reject configs the model cannot honour, naming the field."""
    if not 0 <= cfg.min_range < cfg.max_range:
        raise InputError(f"tof: need 0 <= min_range < max_range, got {cfg.min_range}, "
                         f"{cfg.max_range}")
    if not 0 < cfg.conf_amplitude_low < cfg.conf_amplitude_high:
        raise InputError(f"tof: need 0 < conf_amplitude_low < conf_amplitude_high, got "
                         f"{cfg.conf_amplitude_low}, {cfg.conf_amplitude_high}")
    for name in ("mixed_prob", "flying_removal_prob"):
        if not 0 <= getattr(cfg, name) <= 1:
            raise InputError(f"tof.{name}: expected a probability in [0, 1], "
                             f"got {getattr(cfg, name)}")
    if cfg.gain <= 0 or cfg.amplitude_ref <= 0:
        raise InputError(f"tof: gain and amplitude_ref must be > 0, got {cfg.gain}, "
                         f"{cfg.amplitude_ref}")


def reason_counts(reason: np.ndarray) -> dict[str, int]:
    """Pixel count per cause name, every name present (stable keys for JSON stats)."""
    counts = np.bincount(np.asarray(reason, np.uint8).ravel(), minlength=len(REASON_NAMES))
    return {name: int(counts[i]) for i, name in enumerate(REASON_NAMES)}


@lru_cache(maxsize=16)
def _illumination(h: int, w: int, shape: str, ax: float, ay: float,
                  falloff: float) -> tuple[np.ndarray, np.ndarray]:
    """Emitter profile and mask over normalised image coords; zero outside the mask."""
    x = ((np.arange(w, dtype=np.float32) + 0.5) / w * 2.0 - 1.0)[None, :] / ax
    y = ((np.arange(h, dtype=np.float32) + 0.5) / h * 2.0 - 1.0)[:, None] / ay
    rho2 = x * x + y * y
    if shape == "ellipse":
        inside = rho2 <= 1.0
    elif shape == "hexagon":  # vertices (+-ax, 0) and (+-ax/2, +-ay): flat top and bottom
        inside = (np.abs(y) <= 1.0) & (np.abs(x) <= 1.0 - 0.5 * np.abs(y))
    elif shape == "none":
        inside = np.ones((h, w), bool)
    else:
        raise InputError(f"tof.mask_shape: expected ellipse | hexagon | none, got {shape!r}")
    inside = np.broadcast_to(inside, (h, w))
    illum = np.where(inside, np.exp(-falloff * rho2), 0.0).astype(np.float32)
    illum.setflags(write=False)
    inside = np.ascontiguousarray(inside)
    inside.setflags(write=False)
    return illum, inside


def _depth_edges(inv_z: np.ndarray, r: np.ndarray, a: np.ndarray, ok: np.ndarray):
    """Depth discontinuities and the surface across them.

    Inverse z-depth is affine in image coordinates on any plane, so its second difference
    along a row or column is ~0 on continuous surfaces (grazing floors included) and large
    across a step. Returns (relative curvature, range and amplitude of the neighbour on the
    far side of the step), taken along the axis with the larger curvature.
    """
    best_c = np.zeros_like(inv_z)
    best_r = r.copy()
    best_a = a.copy()
    for axis in (0, 1):
        prev_i, next_i = np.roll(inv_z, 1, axis), np.roll(inv_z, -1, axis)
        both = ok & np.roll(ok, 1, axis) & np.roll(ok, -1, axis)
        border = [slice(None), slice(None)]
        for end in (0, -1):  # np.roll wraps around: the border pixels have one neighbour
            border[axis] = end
            both[tuple(border)] = False
        curv = np.where(both, np.abs(next_i - 2.0 * inv_z + prev_i) / inv_z, 0.0)
        use_next = np.abs(next_i - inv_z) > np.abs(inv_z - prev_i)
        n_r = np.where(use_next, np.roll(r, -1, axis), np.roll(r, 1, axis))
        n_a = np.where(use_next, np.roll(a, -1, axis), np.roll(a, 1, axis))
        better = curv > best_c
        best_c = np.where(better, curv, best_c)
        best_r = np.where(better, n_r, best_r)
        best_a = np.where(better, n_a, best_a)
    return best_c, best_r, best_a


def simulate_tof(view: View, cfg: TofConfig, rng: np.random.Generator) -> TofResult:
    """ToF depth, confidence, amplitude and invalid cause for one view (pure in view, cfg, rng)."""
    _check(cfg)
    prim, behind = view.primary, view.behind
    h, w = prim.depth.shape
    f32 = np.float32

    p_hit = prim.material >= 0
    p_mat = np.where(p_hit, prim.material, 0)
    glass = p_hit & TABLE.transparent[p_mat]
    # the surface the ToF measures: behind the glass, else the first surface
    s_mat = np.where(glass, behind.material, prim.material)
    s_hit = s_mat >= 0
    m = np.where(s_hit, s_mat, 0)
    r_true = np.where(glass, behind.range, prim.range).astype(f32)
    z_true = np.where(glass, behind.depth, prim.depth).astype(f32)
    cos_s = np.where(glass, behind.cos_incidence, prim.cos_incidence).astype(f32)
    s_hit &= np.isfinite(r_true) & (r_true > 0)
    r = np.where(s_hit, r_true, f32(1.0))
    z_over_r = np.where(s_hit, z_true / r, f32(1.0))  # cos of the ray to the optical axis

    illum, inside = _illumination(h, w, cfg.mask_shape, cfg.mask_half_width,
                                  cfg.mask_half_height, cfg.illum_falloff)
    diffuse_ir = TABLE.ir_albedo[m] * (1.0 - TABLE.specular[m])
    cos_s = np.clip(cos_s, 0.0, 1.0)
    amp = cfg.gain * illum * diffuse_ir * cos_s ** f32(cfg.cos_power) / (r * r)

    # glass: two passes through it, Fresnel losses growing at grazing incidence
    cos_p = np.clip(np.where(p_hit, prim.cos_incidence, 1.0), 0.0, 1.0).astype(f32)
    fresnel = cfg.glass_fresnel_f0 + (1.0 - cfg.glass_fresnel_f0) * (1.0 - cos_p) ** 5
    t_ir = TABLE.transmission[p_mat] * cfg.glass_ir_transmission * (1.0 - fresnel)
    amp = np.where(glass, amp * t_ir * t_ir, amp)
    amp = np.where(s_hit, amp, 0.0).astype(f32)

    # mirror-like return of the first surface (glass, polished floor), near normal incidence
    rp = np.where(p_hit & np.isfinite(prim.range), prim.range, np.inf).astype(f32)
    lobe = TABLE.shininess[p_mat] * f32(cfg.specular_lobe)
    mirror = (cfg.gain * cfg.specular_gain) * illum * TABLE.specular[p_mat] * cos_p ** lobe
    mirror = np.where(p_hit, mirror / (rp * rp), 0.0)
    saturated = (mirror + amp) > cfg.saturation_amplitude

    # noise draws: always the same arrays in the same order (reproducible, content independent)
    frame_gain = np.exp(cfg.amplitude_frame_jitter * rng.standard_normal())
    amp_noise = rng.standard_normal((h, w), dtype=f32)
    mix_draw = rng.random((h, w), dtype=f32)
    mix_weight = rng.random((h, w), dtype=f32)
    removal_draw = rng.random((h, w), dtype=f32)
    range_draw = rng.standard_normal((h, w), dtype=f32)

    amp = amp * f32(frame_gain) * np.exp(f32(cfg.amplitude_noise) * amp_noise)

    # flying pixels: at a depth edge the footprint sees foreground and background
    returns = s_hit & inside & (amp > 0)
    inv_z = np.where(returns, 1.0 / np.where(s_hit, z_true, 1.0), 1.0).astype(f32)
    curv, r_other, a_other = _depth_edges(inv_z, r, amp, returns)
    mixed = returns & (curv > cfg.edge_jump) & (mix_draw < cfg.mixed_prob)
    r_meas = np.where(mixed, mix_weight * r + (1.0 - mix_weight) * r_other, r)
    amp = np.where(mixed, mix_weight * amp + (1.0 - mix_weight) * a_other, amp).astype(f32)
    flying_removed = mixed & (removal_draw < cfg.flying_removal_prob)

    amp_safe = np.maximum(amp, f32(1e-12))
    sigma = cfg.range_noise * r_meas / np.sqrt(amp_safe / f32(cfg.amplitude_ref))
    sigma = np.clip(sigma, cfg.range_noise_min, cfg.range_noise_max)
    z_meas = ((r_meas + sigma * range_draw) * z_over_r).astype(f32)

    low = amp < cfg.amplitude_threshold
    conditions = [
        ~inside,
        ~s_hit & ~glass,
        glass & ~s_hit,
        s_hit & (z_meas < cfg.min_range),
        s_hit & (z_meas > cfg.max_range),
        saturated,
        glass & low,
        low,
        flying_removed,
    ]
    codes = [OUTSIDE_MASK, NO_SURFACE, GLASS_NO_RETURN, BELOW_MIN_RANGE, BEYOND_MAX_RANGE,
             SATURATED, GLASS_NO_RETURN, LOW_AMPLITUDE, FLYING_PIXEL]
    reason = np.select(conditions, codes, VALID).astype(np.uint8)
    valid = reason == VALID

    ramp = np.log(amp_safe / f32(cfg.conf_amplitude_low))
    ramp /= f32(np.log(cfg.conf_amplitude_high / cfg.conf_amplitude_low))
    conf = np.where(valid, np.clip(ramp, 0.0, 1.0), 0.0).astype(f32)
    depth = np.where(valid, z_meas, 0.0).astype(f32)
    return TofResult(depth=depth, conf=conf, amplitude=amp, reason=reason)
