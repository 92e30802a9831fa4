"""Simulated RGB camera: shades the surfaces of a :class:`View` into an 8-bit colour image.

Shading (linear light) of a surface point with albedo ``a`` (material albedo times a
procedural texture of its ``uv`` coordinates), normal ``n`` and view direction ``v``::

    L = a * (ambient + sum_i I_i c_i max(n.l_i, 0) / d_i^2)                        Lambert
      + sum_i I_i c_i ks (s_i + 8) / (8 pi) max(n.h_i, 0)^s_i / d_i^2              Blinn-Phong
      + ks * F(cos) * reflection_gain * E                                          sheen

with ``s_i`` the material shininess widened by the lamp's angular size (``_light_terms``; no
highlight below ``min_specular``),
``E`` the mean colour of the scene (what a polished surface dimly mirrors) and ``F``
Schlick's Fresnel term. Glass (primary material transparent) shows the surface behind it,
shaded with the same function (without point-light highlights), tinted by
``albedo * transmission`` and weighted by ``1 - F``, plus ``F * E`` and its own highlight;
``F`` grows towards grazing angles.

Only the ``max_lights`` most important lights of a frame are shaded; the others add their
mean irradiance to the ambient term (bounded cost in corridors full of lamps).

The camera then applies auto-exposure with a per-frame jitter, a white-balance jitter,
vignetting, shot + read noise (in linear sensor units) and gamma through a 12-bit look-up
table. Textures depend only on ``uv``, material and object ids, so they are stable across
frames; every random choice comes from the generator passed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.surface import Light, SurfaceSample, View

_F32 = np.float32
_LUT_BITS = 12


@dataclass
class RgbConfig:
    """Camera and shading constants (``conf/rgb/default.yaml`` holds the same values)."""

    auto_exposure: bool = True  # scale each frame's log-average luminance to ae_target
    ae_target: float = 0.18  # linear log-average luminance after auto-exposure
    exposure: float = 1.0  # fixed linear gain (multiplies the auto-exposure when that is on)
    exposure_jitter: float = 0.15  # per-frame exposure factor, log-uniform in exp(+-jitter)
    white_balance_jitter: float = 0.04  # per-frame red / blue gains, log-uniform in exp(+-j)
    gamma: float = 2.2  # display gamma (encoded = linear ** (1 / gamma))
    vignetting: float = 0.3  # brightness loss in the image corners
    full_well: float = 1500.0  # electrons at full scale (shot noise std = sqrt(e-)); 0 = none
    read_noise: float = 0.004  # read noise std, fraction of full scale
    background: tuple[float, float, float] = (0.02, 0.02, 0.025)  # linear radiance of misses
    light_min_distance: float = 0.3  # metres; avoids the inverse-square blow-up at a lamp
    light_radius: float = 0.2  # metres; lamp size, bounds the brightness of mirror images
    max_lights: int = 6  # lights shaded per frame (the rest join the ambient term); 0 = all
    min_specular: float = 0.05  # surfaces with a lower specular share get no highlight
    glass_f0: float = 0.05  # glass reflectance at normal incidence (Schlick)
    floor_f0: float = 0.04  # reflectance at normal incidence of opaque specular surfaces
    reflection_gain: float = 0.8  # how bright the mirrored scene mean E is
    texture_contrast: float = 1.0  # scales every procedural texture's contrast
    grout_width: float = 0.006  # metres, tile grout lines
    object_tint: float = 0.06  # per-object albedo variation (same material, different object)


# ----------------------------------------------------------------------------- textures


# A fixed table of uniform noise (not the per-frame generator: textures must not change
# between frames). Lattice value noise is a bilinear look-up with wrap-around (cv2.remap).
_NOISE = np.random.default_rng(0x5EED).random((256, 256), dtype=_F32)
_NOISE.setflags(write=False)
_REMAP_COLS = 256  # cv2.remap needs maps under 32767 per side: fold (N,) into (rows, 256)


def _lookup(x: np.ndarray, y: np.ndarray, interpolation: int) -> np.ndarray:
    n = x.shape[0]
    if n == 0:
        return np.zeros(0, _F32)
    # wrap into the table: remap's fixed-point maps overflow on large coordinates
    x = x - _F32(256.0) * np.floor(x * _F32(1.0 / 256.0))
    y = y - _F32(256.0) * np.floor(y * _F32(1.0 / 256.0))
    rows = -(-n // _REMAP_COLS)
    pad = rows * _REMAP_COLS - n
    mx = np.pad(x.astype(_F32, copy=False), (0, pad)).reshape(rows, _REMAP_COLS)
    my = np.pad(y.astype(_F32, copy=False), (0, pad)).reshape(rows, _REMAP_COLS)
    out = cv2.remap(_NOISE, mx, my, interpolation, borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1)[:n]


def _value_noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth lattice value noise in [0, 1) with unit period; ``seed`` offsets the lattice."""
    return _lookup(x + _F32(61.7 * seed), y + _F32(23.3 * seed), cv2.INTER_LINEAR)


def _cell_noise(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """One uniform value per integer lattice cell (``ix``, ``iy`` are floored floats)."""
    return _lookup(ix + _F32(61 * seed), iy + _F32(23 * seed), cv2.INTER_NEAREST)


# Texture functions take coordinates (u, v) in texture periods, the period ``scale`` (m) and
# the pixel footprint ``fp`` in periods; detail finer than about two pixels fades out
# (``_fade``) and thin lines widen to one pixel with their darkness spread over it, so
# distant tiles and fabrics do not alias into speckle.


def _fade(fp, period):
    """Contrast kept by a pattern of ``period`` seen through a pixel of footprint ``fp``."""
    return np.minimum(_F32(period) / (2.0 * fp), _F32(1.0))


def _lines(frac_u, frac_v, width, fp, darkness):
    """Brightness factor of grid lines of ``width`` (periods), anti-aliased over ``fp``."""
    w = np.maximum(width, fp)
    on = (frac_u < w) | (frac_v < w)
    return np.where(on, 1.0 - darkness * np.minimum(width / fp, _F32(1.0)), _F32(1.0))


def _tiles(u, v, scale, fp, seed, cfg):
    iu, iv = np.floor(u), np.floor(v)
    tone = 0.2 * (_cell_noise(iu, iv, seed) - 0.5) * _fade(fp, 1.0)
    tone += 0.08 * (_value_noise(u * 3.0, v * 3.0, seed + 1) - 0.5) * _fade(fp, 1.0 / 3.0)
    grout = _lines(u - iu, v - iv, cfg.grout_width / scale, fp, _F32(0.45))
    return (1.0 + tone) * grout


def _wood(u, v, scale, fp, seed, cfg):
    plank = np.floor(v)  # planks of width `scale`, grain running along u
    zero = np.zeros_like(plank)
    wobble = 2.5 * _value_noise(u * 0.7, v * 3.0, seed)
    phase = u * 0.35 + 5.0 * _cell_noise(plank, zero, seed + 3) + wobble
    rings = 0.1 * np.sin(phase * _F32(2.0 * np.pi * 1.7)) * _fade(fp, 0.3)
    tone = 0.22 * (_cell_noise(plank, zero, seed + 5) - 0.5) * _fade(fp, 1.0)
    seam = _lines(np.ones_like(u), v - plank, np.minimum(0.004 / scale, 0.08), fp, _F32(0.4))
    return (1.0 + tone + rings) * seam


def _fabric(u, v, scale, fp, seed, cfg):
    weave = np.sin(u * _F32(2.0 * np.pi)) * np.sin(v * _F32(2.0 * np.pi))
    mottle = _value_noise(u * 0.05, v * 0.05, seed) - 0.5
    return 1.0 + 0.07 * weave * _fade(fp, 1.0) + 0.12 * mottle


def _paint(u, v, scale, fp, seed, cfg):
    n = 0.6 * (_value_noise(u, v, seed) - 0.5)
    n += 0.4 * (_value_noise(u * 4.0, v * 4.0, seed + 1) - 0.5) * _fade(fp, 0.25)
    return 1.0 + 0.06 * n


def _carpet(u, v, scale, fp, seed, cfg):
    fibre = _cell_noise(np.floor(u), np.floor(v), seed) - 0.5
    patch = _value_noise(u * 0.04, v * 0.04, seed + 1) - 0.5
    return 1.0 + 0.3 * fibre * _fade(fp, 1.0) + 0.15 * patch


def _noise(u, v, scale, fp, seed, cfg):
    n = 0.65 * (_value_noise(u, v, seed) - 0.5) * _fade(fp, 1.0)
    n += 0.35 * (_value_noise(u * 3.0, v * 3.0, seed + 2) - 0.5) * _fade(fp, 1.0 / 3.0)
    return 1.0 + 0.5 * n


_TEXTURES = {"tiles": _tiles, "wood": _wood, "fabric": _fabric, "paint": _paint,
             "carpet": _carpet, "noise": _noise}


def _texture_factor(mat: np.ndarray, uv: np.ndarray, footprint: np.ndarray,
                    cfg: RgbConfig) -> np.ndarray:
    """Brightness factor (N,) of each sample's procedural texture; ``footprint`` in metres."""
    out = np.ones(mat.shape, _F32)
    kinds = TABLE.texture[mat]
    for k in np.unique(kinds):
        fn = _TEXTURES.get(TABLE.texture_kinds[k])
        if fn is None:
            continue
        sel = np.flatnonzero(kinds == k)
        scale = TABLE.texture_scale[mat[sel]]
        u = uv[sel, 0] / scale
        v = uv[sel, 1] / scale
        out[sel] = fn(u, v, scale, footprint[sel] / scale, 1 + int(k), cfg)
    return 1.0 + _F32(cfg.texture_contrast) * (out - 1.0)


def _pixel_angle(ray_dirs: np.ndarray) -> float:
    """Angle (rad) between neighbouring pixel rays at the image centre."""
    h, w = ray_dirs.shape[:2]
    if w < 2:
        return 1e-3
    a, b = ray_dirs[h // 2, w // 2 - 1], ray_dirs[h // 2, w // 2]
    return float(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))) or 1e-3


def _object_tint(obj: np.ndarray, strength: float) -> np.ndarray:
    """Per-object albedo factor (3, N) in 1 +- strength: objects of one material differ."""
    o = obj.astype(_F32)
    tint = np.stack([_cell_noise(o, np.full_like(o, c), 7) for c in (0.0, 1.0, 2.0)])
    return 1.0 + _F32(2.0 * strength) * (tint - 0.5)


# ----------------------------------------------------------------------------- shading


def _schlick(cos: np.ndarray, f0: float) -> np.ndarray:
    return f0 + (1.0 - f0) * (1.0 - np.clip(cos, 0.0, 1.0)) ** 5


_CHUNK = 16384  # pixels per block of the light loop: temporaries stay in cache
_LUMA = np.array([0.2126, 0.7152, 0.0722], _F32)

# Colours are planar (3, N) inside the shader: broadcasting over a trailing axis of 3 is
# several times slower in NumPy than over contiguous rows.


def _light_terms(lights: list[Light], cfg: RgbConfig, p, n, v, shininess, glossy: bool):
    """Lambert irradiance (L, N) of each point light and, for glossy surfaces, its
    Blinn-Phong highlight per unit ``ks`` (L, N); matte surfaces skip the costly lobe.

    The lobe (n.h)^s is widened by the lamp's angular size (radius ``light_radius`` at
    distance d): s_eff = 1 / (1 / s + (R / d)^2 / 8), normalised by (s_eff + 8) / (8 pi).
    A glossy surface gets the usual highlight; a mirror-like one shows the lamp's image at
    its radiance I / (pi R^2), however far the lamp is.
    """
    count = len(p[0])
    irr = np.empty((len(lights), count), _F32)
    lobe = np.zeros((len(lights), count), _F32) if glossy else None
    min_d2 = _F32(cfg.light_min_distance ** 2)
    size2 = _F32(cfg.light_radius ** 2 / 8.0)
    inv_s = 1.0 / np.maximum(shininess, _F32(1e-3))
    for a in range(0, count, _CHUNK):
        b = min(a + _CHUNK, count)
        px, py, pz, nx, ny, nz, vx, vy, vz = (c[a:b] for c in (*p, *n, *v))
        inv_s_c = inv_s[a:b]
        ndv = nx * vx + ny * vy + nz * vz
        for i, light in enumerate(lights):
            lp = np.asarray(light.position, _F32)
            lx, ly, lz = lp[0] - px, lp[1] - py, lp[2] - pz
            d2 = np.maximum(lx * lx + ly * ly + lz * lz, min_d2)
            inv_d = 1.0 / np.sqrt(d2)
            inv_d2 = inv_d * inv_d
            lx *= inv_d
            ly *= inv_d
            lz *= inv_d
            ndl = nx * lx + ny * ly + nz * lz
            irr[i, a:b] = np.maximum(ndl, _F32(0.0)) * inv_d2
            if lobe is None:
                continue
            # n.h with h = (l + v) / |l + v| and |l + v|^2 = 2 + 2 l.v (unit l and v)
            ldv = lx * vx + ly * vy + lz * vz
            ndh = (ndl + ndv) / np.sqrt(np.maximum(2.0 + 2.0 * ldv, _F32(1e-12)))
            inv_s_eff = inv_s_c + size2 * inv_d2
            # the lobe is below 1e-3 unless n.h > 1 - 6.9 / s_eff: evaluate it only there
            on = np.flatnonzero((ndh > 1.0 - _F32(6.9) * inv_s_eff) & (ndl > 0))
            if len(on):
                s_eff = 1.0 / inv_s_eff[on]
                shape = np.exp(s_eff * np.log(ndh[on]))
                lobe[i, a + on] = shape * (s_eff + 8.0) * inv_d2[on]
    if lobe is not None:
        lobe *= _F32(1.0 / (8.0 * np.pi))
    return irr, lobe


def _colours(lights: list[Light]) -> np.ndarray:
    """(3, L) radiant intensity colour of each light."""
    return np.array([np.asarray(li.colour, _F32) * _F32(li.intensity) for li in lights],
                    _F32).reshape(len(lights), 3).T.copy()


def _light_budget(view: View, cfg: RgbConfig) -> tuple[list[Light], np.ndarray]:
    """The ``max_lights`` lights that matter most here, and the rest folded into ambient.

    Each light is scored by its mean diffuse irradiance over a sparse sample of the visible
    surface; dropped lights add that mean irradiance (coloured) to the ambient term, so
    the frame keeps its brightness while shading cost stays bounded. Returns the lights
    and the (3, 1) ambient colour.
    """
    ambient = np.full((3, 1), view.ambient, _F32)
    lights = list(view.lights)
    if cfg.max_lights <= 0 or len(lights) <= cfg.max_lights:
        return lights, ambient
    prim = view.primary
    hit = np.flatnonzero(prim.material.reshape(-1) >= 0)
    sample = hit[::max(len(hit) // 512, 1)]
    p = prim.point.reshape(-1, 3)[sample].astype(_F32)
    n = prim.normal.reshape(-1, 3)[sample].astype(_F32)
    pos = np.array([np.asarray(li.position, _F32) for li in lights], _F32)
    d = pos[None, :, :] - p[:, None, :]  # (S, L, 3)
    d2 = np.maximum((d * d).sum(-1), _F32(cfg.light_min_distance ** 2))
    ndl = np.maximum((d * n[:, None, :]).sum(-1), 0.0) / np.sqrt(d2)
    mean_irr = (ndl / d2).mean(axis=0) if len(sample) else np.zeros(len(lights), _F32)
    colours = _colours(lights)
    order = np.argsort(-(mean_irr * (_LUMA @ colours)), kind="stable")
    keep = np.sort(order[: cfg.max_lights])
    drop = order[cfg.max_lights:]
    ambient = ambient + (colours[:, drop] @ mean_irr[drop])[:, None]
    return [lights[i] for i in keep], ambient.astype(_F32)


def _shade(s: SurfaceSample, idx: np.ndarray | None, view: View, lights: list[Light],
           ambient: np.ndarray, cfg: RgbConfig, highlights: bool = True):
    """Direct light on surface ``s`` at flat pixel indices ``idx`` (None: every pixel).

    ``highlights=False`` shades every surface as matte for the point-light lobe (used
    behind glass, where the glass's own highlight and tint dominate; it saves the cost).

    Returns (diffuse radiance (3, N), highlight (3, N), specular strength (N,), cos of
    incidence (N,)); the caller adds the mirrored scene once it knows the scene mean.
    Misses must be masked by the caller (they are shaded as material 0).
    """
    def take(a: np.ndarray, c: int) -> np.ndarray:
        flat = a.reshape(-1, c) if c > 1 else a.reshape(-1)
        return flat if idx is None else flat[idx]

    mat = np.maximum(take(s.material, 1), 0).astype(np.int64)
    cos = np.clip(take(s.cos_incidence, 1), 0.0, 1.0)
    rng_m = take(s.range, 1)
    footprint = np.where(np.isfinite(rng_m), rng_m, 0.0) * _F32(_pixel_angle(view.ray_dirs))
    footprint = np.maximum(footprint / np.maximum(cos, _F32(0.1)), _F32(1e-6))
    albedo = np.take(np.ascontiguousarray(TABLE.albedo.T), mat, axis=1)  # (3, N)
    albedo *= _texture_factor(mat, take(s.uv, 2), footprint, cfg)
    if cfg.object_tint:
        albedo *= _object_tint(take(s.obj, 1), cfg.object_tint)
    ks = TABLE.specular[mat]
    shin = TABLE.shininess[mat]
    p = tuple(np.ascontiguousarray(c) for c in take(s.point, 3).T)
    n = tuple(np.ascontiguousarray(c) for c in take(s.normal, 3).T)
    v = tuple(np.ascontiguousarray(-c) for c in take(view.ray_dirs, 3).T)
    colours = _colours(lights)
    is_glossy = (ks >= cfg.min_specular) & highlights
    glossy_idx = np.flatnonzero(is_glossy)
    if len(glossy_idx) == 0 or len(glossy_idx) > len(mat) // 2:  # one set: no gathers
        e, lobe = _light_terms(lights, cfg, p, n, v, shin, len(glossy_idx) > 0)
        irr = colours @ e
        highlight = (ks * is_glossy) * (colours @ lobe) if lobe is not None else \
            np.zeros_like(irr)
    else:  # mostly matte: two disjoint sets, matte pixels skip the lobe
        irr = np.empty((3, len(mat)), _F32)
        highlight = np.zeros((3, len(mat)), _F32)
        for sel, glossy in ((np.flatnonzero(~is_glossy), False), (glossy_idx, True)):
            e, lobe = _light_terms(lights, cfg, tuple(c[sel] for c in p),
                                   tuple(c[sel] for c in n), tuple(c[sel] for c in v),
                                   shin[sel], glossy)
            irr[:, sel] = colours @ e
            if lobe is not None:
                highlight[:, sel] = ks[sel] * (colours @ lobe)
    irr += ambient
    irr *= albedo
    return irr, highlight, ks, cos


def _scene_radiance(view: View, cfg: RgbConfig) -> np.ndarray:
    """Linear radiance (3, H, W) of the scene, glass transmission and reflections included."""
    prim, behind = view.primary, view.behind
    h, w = prim.depth.shape
    background = np.asarray(cfg.background, _F32).reshape(3, 1)

    p_mat = prim.material.reshape(-1)
    hit = p_mat >= 0
    glass = hit & TABLE.transparent[np.maximum(p_mat, 0)]
    opaque = hit & ~glass

    lights, ambient = _light_budget(view, cfg)
    diff, hl, ks, cos = _shade(prim, None, view, lights, ambient, cfg)  # all pixels: no gathers
    # the scene mean: what polished floors and glass dimly mirror
    n_opaque = int(opaque.sum())
    mean = diff @ opaque.astype(_F32) / n_opaque if n_opaque else background[:, 0]
    env = (_F32(cfg.reflection_gain) * mean).astype(_F32).reshape(3, 1)
    out = diff
    out += hl
    out += (ks * _schlick(cos, cfg.floor_f0)) * env
    out = np.where(hit, out, background)

    glass_idx = np.flatnonzero(glass)
    if len(glass_idx):
        b_mat = behind.material.reshape(-1)[glass_idx]
        seen = np.repeat(background, len(glass_idx), axis=1)
        b_hit = np.flatnonzero(b_mat >= 0)
        if len(b_hit):
            bd, bh, bks, bcos = _shade(behind, glass_idx[b_hit], view, lights, ambient, cfg,
                                       highlights=False)
            seen[:, b_hit] = bd + bh + (bks * _schlick(bcos, cfg.floor_f0)) * env
        g_mat = p_mat[glass_idx].astype(np.int64)
        fresnel = _schlick(cos[glass_idx], cfg.glass_f0)
        tint = np.take(np.ascontiguousarray(TABLE.albedo.T), g_mat, axis=1)
        tint *= TABLE.transmission[g_mat]
        out[:, glass_idx] = tint * seen * (1.0 - fresnel) + fresnel * env + hl[:, glass_idx]
    return out.reshape(3, h, w)


# ----------------------------------------------------------------------------- camera


@lru_cache(maxsize=8)
def _vignette(h: int, w: int, strength: float) -> np.ndarray:
    y = (np.arange(h, dtype=_F32) + 0.5) / h * 2.0 - 1.0
    x = (np.arange(w, dtype=_F32) + 0.5) / w * 2.0 - 1.0
    r2 = (x[None, :] ** 2 + y[:, None] ** 2) / 2.0  # 1 in the corners
    v = (1.0 - strength * r2).astype(_F32)
    v.setflags(write=False)
    return v


@lru_cache(maxsize=4)
def _gamma_lut(gamma: float) -> np.ndarray:
    x = np.arange(1 << _LUT_BITS, dtype=np.float64) / ((1 << _LUT_BITS) - 1)
    lut = np.round(255.0 * x ** (1.0 / gamma)).astype(np.uint8)
    lut.setflags(write=False)
    return lut


def render_rgb(view: View, cfg: RgbConfig, rng: np.random.Generator) -> np.ndarray:
    """Render the view as an (H, W, 3) uint8 RGB image (pure in view, cfg and rng)."""
    radiance = _scene_radiance(view, cfg)  # (3, H, W)
    h, w = radiance.shape[1:]

    exposure = cfg.exposure * np.exp(rng.uniform(-cfg.exposure_jitter, cfg.exposure_jitter))
    wb = np.exp(rng.uniform(-cfg.white_balance_jitter, cfg.white_balance_jitter, 2))
    noise = rng.standard_normal((3, h, w), dtype=_F32)
    if cfg.auto_exposure:
        # log-average ("key") luminance: lamps and highlights do not darken the frame
        lum = _LUMA @ radiance.reshape(3, -1)
        key = float(np.exp(np.mean(np.log(lum + _F32(1e-4)))))
        exposure *= cfg.ae_target / key
    gains = (np.array([wb[0], 1.0, wb[1]], _F32) * _F32(exposure)).reshape(3, 1, 1)
    x = radiance * gains
    x *= _vignette(h, w, float(cfg.vignetting))
    np.clip(x, 0.0, 1.0, out=x)
    shot = _F32(1.0 / cfg.full_well) if cfg.full_well > 0 else _F32(0.0)
    std = np.sqrt(x * shot + _F32(cfg.read_noise ** 2))
    std *= noise
    x += std
    np.clip(x, 0.0, 1.0, out=x)
    codes = (x * _F32((1 << _LUT_BITS) - 1) + _F32(0.5)).astype(np.uint16)
    planes = np.take(_gamma_lut(float(cfg.gamma)), codes)
    return cv2.merge([planes[0], planes[1], planes[2]])
