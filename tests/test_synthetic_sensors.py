"""Simulated sensors of the synthetic world: ToF failure model, RGB renderer, teacher.

Views are built by hand from planes seen by a pinhole camera at the origin whose optical
frame is the world frame (x right, y down, z forward).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from distill.config import ConfigError, compose, to_dataclass
from distill.data.synthetic import tof as tof_mod
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.rgb import RgbConfig, render_rgb
from distill.data.synthetic.surface import Light, SurfaceSample, View
from distill.data.synthetic.teacher import SimulatedTeacher, TeacherSimConfig, predict
from distill.data.synthetic.tof import TofConfig, invalid_fraction, reason_counts, simulate_tof

H, W = 24, 32
F = 30.0  # focal length, pixels (about 56 degrees horizontal field)


# ----------------------------------------------------------------------------- view helpers


def rays(h: int = H, w: int = W, f: float = F) -> np.ndarray:
    u = np.arange(w, dtype=np.float32) + 0.5 - w / 2
    v = np.arange(h, dtype=np.float32) + 0.5 - h / 2
    d = np.stack(np.broadcast_arrays(u[None, :] / f, v[:, None] / f, np.float32(1)), axis=-1)
    return (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)


def miss(h: int = H, w: int = W) -> SurfaceSample:
    inf = np.full((h, w), np.inf, np.float32)
    return SurfaceSample(
        depth=inf, range=inf.copy(), point=np.zeros((h, w, 3), np.float32),
        normal=np.zeros((h, w, 3), np.float32), cos_incidence=np.zeros((h, w), np.float32),
        material=np.full((h, w), -1, np.int16), obj=np.full((h, w), -1, np.int32),
        cls=np.full((h, w), 255, np.uint8), uv=np.zeros((h, w, 2), np.float32))


def plane(ray: np.ndarray, normal, offset: float, material: str, obj: int = 0,
          cls: int = 1) -> SurfaceSample:
    """Plane n.x = offset seen from the origin; pixels whose ray misses it are misses."""
    n = np.asarray(normal, np.float32)
    n = n / np.linalg.norm(n)
    h, w = ray.shape[:2]
    denom = ray @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(denom) > 1e-6, offset / denom, -1.0)
    hit = t > 0
    s = miss(h, w)
    point = ray * np.where(hit, t, 0)[..., None]
    facing = np.where((denom > 0)[..., None], -n, n)  # normal towards the camera
    a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    s.depth[hit] = point[hit][:, 2]
    s.range[hit] = t[hit]
    s.point[hit] = point[hit]
    s.normal[hit] = facing[hit]
    s.cos_incidence[hit] = np.abs(denom[hit])
    s.material[hit] = TABLE.id(material)
    s.obj[hit] = obj
    s.cls[hit] = cls
    s.uv[hit] = np.stack([point[hit] @ a, point[hit] @ b], axis=-1)
    return s


def select(mask: np.ndarray, a: SurfaceSample, b: SurfaceSample) -> SurfaceSample:
    """Per pixel: ``a`` where mask, else ``b``."""
    out = {}
    for f in dataclasses.fields(SurfaceSample):
        x, y = getattr(a, f.name), getattr(b, f.name)
        m = mask if x.ndim == 2 else mask[..., None]
        out[f.name] = np.where(m, x, y).astype(x.dtype)
    return SurfaceSample(**out)


def view(primary: SurfaceSample, behind: SurfaceSample | None = None, lights=None,
         ambient: float = 0.1) -> View:
    h, w = primary.depth.shape
    if lights is None:
        lights = [Light(position=np.array([0.0, -1.5, 1.0], np.float32), intensity=3.0)]
    return View(primary=primary, behind=behind if behind is not None else primary,
                ray_dirs=rays(h, w), cam_position=np.zeros(3, np.float32), lights=lights,
                ambient=ambient, frame_index=0, time_s=0.0)


def wall(dist: float, material: str = "wall_paint_white", obj: int = 0, h=H, w=W) -> View:
    return view(plane(rays(h, w), (0, 0, 1), dist, material, obj))


def floor(material: str, height: float = 0.3, h=H, w=W) -> View:
    """A floor plane ``height`` below the camera and a far wall closing the view."""
    ray = rays(h, w)
    fl = plane(ray, (0, 1, 0), height, material, obj=1, cls=0)
    back = plane(ray, (0, 0, 1), 4.5, "wall_paint_white", obj=2)
    return view(select(fl.hit & (fl.depth < 4.5), fl, back))


def no_mask(**kw) -> TofConfig:
    """ToF config without the illumination mask / falloff, so geometry alone decides."""
    return TofConfig(mask_shape="none", illum_falloff=0.0, **kw)


# ----------------------------------------------------------------------------- configs


def test_disparity_yaml_builds_and_overrides():
    cfg = compose("teacher_sim/relative_disparity", ["teacher_sim.scale_max=9.0"])
    teacher = to_dataclass(TeacherSimConfig, cfg.teacher_sim, "teacher_sim")
    assert teacher.kind == "relative_disparity" and teacher.shift_max > 0
    assert teacher.scale_max == 9.0
    SimulatedTeacher(teacher)  # validates
    with pytest.raises(ConfigError, match="unknown keys"):
        to_dataclass(TofConfig, {"gian": 2.0}, "tof")


# ----------------------------------------------------------------------------- ToF


def test_white_wall_at_2m_valid_and_accurate():
    res = simulate_tof(wall(2.0), TofConfig(), np.random.default_rng(0))
    assert res.depth.dtype == np.float32 and res.reason.dtype == np.uint8
    valid = res.depth > 0
    # the default ellipse mask only clips the image corners
    assert valid.mean() > 0.9
    assert np.all(res.reason[~valid] == tof_mod.OUTSIDE_MASK)
    assert np.median(res.conf[valid]) > 0.75
    assert np.abs(res.depth[valid] - 2.0).max() < 0.05
    # amplitude model by hand at the centre: gain * 0.8 * (1 - 0.03) * 1 / 2^2 (+- noise)
    centre = res.amplitude[H // 2 - 1:H // 2 + 1, W // 2 - 1:W // 2 + 1]
    assert np.allclose(centre, 0.8 * 0.97 / 4.0, rtol=0.4)
    assert invalid_fraction(res.depth) == pytest.approx(1 - valid.mean())


def test_wall_beyond_max_range_invalid():
    res = simulate_tof(wall(6.0), no_mask(), np.random.default_rng(0))
    assert np.all(res.depth == 0) and np.all(res.conf == 0)
    assert np.all(res.reason == tof_mod.BEYOND_MAX_RANGE)
    assert invalid_fraction(res.depth) == 1.0


def test_wall_below_min_range_invalid():
    res = simulate_tof(wall(0.15, "wall_paint_grey"), no_mask(), np.random.default_rng(0))
    assert np.all(res.reason == tof_mod.BELOW_MIN_RANGE)


def test_dark_wall_low_amplitude():
    cfg = no_mask()
    res = simulate_tof(wall(4.0, "door_dark"), cfg, np.random.default_rng(0))
    # 0.05 * 0.9 / 16 = 0.0028 < 0.008: every pixel drops
    assert np.all(res.reason == tof_mod.LOW_AMPLITUDE)
    assert invalid_fraction(res.depth) == 1.0
    # the white wall at the same distance is kept: 0.8 * 0.97 / 16 = 0.049
    assert invalid_fraction(simulate_tof(wall(4.0), cfg, np.random.default_rng(0)).depth) < 0.05


def test_polished_floor_loses_far_pixels_matte_keeps_more():
    cfg = no_mask()
    pol = simulate_tof(floor("floor_tile_polished"), cfg, np.random.default_rng(1))
    mat = simulate_tof(floor("floor_tile_matte"), cfg, np.random.default_rng(1))
    fl = floor("floor_tile_polished").primary
    is_floor = fl.cls == 0
    far = is_floor & (fl.depth > 2.0)
    near = is_floor & (fl.depth < 1.0)
    assert (pol.depth[far] > 0).mean() < 0.1
    assert (pol.depth[near] > 0).mean() > 0.8
    assert (mat.depth[is_floor] > 0).mean() > (pol.depth[is_floor] > 0).mean() + 0.2
    assert np.all(pol.reason[far & (pol.depth == 0)] == tof_mod.LOW_AMPLITUDE)


def glass_view(glass_dist=1.0, wall_dist=3.0, material="glass_clear", tilt=0.0) -> View:
    ray = rays()
    g = plane(ray, (tilt, 0, 1), glass_dist, material, obj=5, cls=4)
    back = plane(ray, (0, 0, 1), wall_dist, "wall_paint_white", obj=6)
    left = np.zeros((H, W), bool)
    left[:, : W // 2] = True
    return view(select(left & g.hit, g, back), back)


@pytest.mark.parametrize("material, wall_dist", [("glass_clear", 2.0), ("glass_tinted", 4.0)])
def test_glass_returns_wall_behind_or_nothing(material, wall_dist):
    v = glass_view(1.0, wall_dist, material, tilt=0.4)  # tilted: no mirror saturation
    res = simulate_tof(v, no_mask(), np.random.default_rng(2))
    on_glass = np.zeros((H, W), bool)
    on_glass[:, : W // 2 - 1] = True
    d = res.depth[on_glass]
    assert np.all((d == 0) | (np.abs(d - v.behind.depth[on_glass]) < 0.2))
    assert not np.any(np.abs(d - v.primary.depth[on_glass]) < 0.2)
    assert np.all(np.isin(res.reason[on_glass][d == 0], [tof_mod.GLASS_NO_RETURN]))
    if material == "glass_clear":  # 0.8 / 4 * (0.85 * 0.45 * 0.96)^2 = 0.027 > 0.008: kept
        assert (d > 0).mean() > 0.9
    else:  # 0.8 / 16 * (0.55 * 0.45 * 0.96)^2 = 0.003: lost
        assert (d > 0).mean() < 0.05


def test_glass_near_normal_incidence_saturates():
    res = simulate_tof(glass_view(1.0, 3.0), no_mask(), np.random.default_rng(0))
    centre = res.reason[H // 2 - 1:H // 2 + 1, W // 2 - 3:W // 2 - 1]
    assert np.all(centre == tof_mod.SATURATED)


def test_depth_step_mixed_pixels_only_near_edge():
    ray = rays()
    near, far = plane(ray, (0, 0, 1), 1.0, "wall_paint_white"), \
        plane(ray, (0, 0, 1), 3.0, "wall_paint_white", obj=1)
    left = np.zeros((H, W), bool)
    left[:, : W // 2] = True
    v = view(select(left, near, far))
    cfg = no_mask(mixed_prob=1.0, flying_removal_prob=0.5)
    res = simulate_tof(v, cfg, np.random.default_rng(3))
    truth = v.primary.depth
    off = (res.depth > 0) & (np.abs(res.depth - truth) > 0.1)
    cols = np.nonzero(off.any(axis=0))[0]
    assert set(cols) <= {W // 2 - 1, W // 2}
    edge = res.depth[:, W // 2 - 1:W // 2 + 1]
    mixed = (edge > 1.1) & (edge < 2.9)
    assert mixed.sum() > 3  # surviving flying pixels lie between the two surfaces
    assert (res.reason == tof_mod.FLYING_PIXEL).sum() > 3
    assert np.all(res.reason[:, : W // 2 - 1] == 0) and np.all(res.reason[:, W // 2 + 1:] == 0)


def depth_error_std(dist: float, material: str, seed: int = 0) -> float:
    res = simulate_tof(wall(dist, material, h=48, w=64), no_mask(), np.random.default_rng(seed))
    centre = res.depth[20:28, 28:36]  # within 8 degrees of the axis: range ~ depth
    assert np.all(centre > 0)
    return float(np.std(centre - dist))


def test_noise_grows_with_range_and_lower_albedo():
    white_1, white_3 = depth_error_std(1.0, "wall_paint_white"), depth_error_std(3.0,
                                                                                 "wall_paint_white")
    grey_3 = depth_error_std(3.0, "wall_paint_grey")
    # sigma = k r / sqrt(A): r^2 growth for the same material, 1/sqrt(albedo) between materials
    assert white_3 > 5 * white_1
    assert grey_3 > 1.2 * white_3
    # by hand: 0.0015 * 1 m / sqrt(0.8 * 0.97 * 1 / 1^2) = 1.7 mm
    assert white_1 == pytest.approx(0.0015 / np.sqrt(0.8 * 0.97), rel=0.25)


def test_flicker_only_near_threshold():
    cfg = no_mask(mixed_prob=0.0)  # amplitude noise alone (flying pixels are random too)
    v = floor("floor_tile_matte", h=48, w=64)
    a = simulate_tof(v, cfg, np.random.default_rng(10))
    b = simulate_tof(v, cfg, np.random.default_rng(11))
    flips = (a.depth > 0) != (b.depth > 0)
    assert flips.any()
    # noiseless amplitude, from a run without amplitude noise
    quiet = simulate_tof(v, no_mask(amplitude_noise=0.0, amplitude_frame_jitter=0.0,
                                    mixed_prob=0.0),
                         np.random.default_rng(0)).amplitude
    ratio = np.abs(np.log(quiet[flips] / cfg.amplitude_threshold))
    assert ratio.max() < 5 * cfg.amplitude_noise
    assert flips.mean() < 0.25


def test_conf_monotone_in_amplitude_and_zero_when_invalid():
    res = simulate_tof(floor("floor_tile_matte", h=48, w=64), TofConfig(),
                       np.random.default_rng(4))
    valid = res.depth > 0
    assert np.all(res.conf[~valid] == 0)
    assert np.all((res.conf >= 0) & (res.conf <= 1))
    order = np.argsort(res.amplitude[valid])
    assert np.all(np.diff(res.conf[valid][order]) >= 0)
    assert (res.conf[valid] < 0.5).any()  # weak but valid returns keep a low confidence
    # the documented ramp at one amplitude, by hand
    cfg = TofConfig()
    a = res.amplitude[valid][0]
    expect = np.log(a / cfg.conf_amplitude_low) / np.log(cfg.conf_amplitude_high /
                                                          cfg.conf_amplitude_low)
    assert res.conf[valid][0] == pytest.approx(np.clip(expect, 0, 1), abs=1e-5)


def test_illumination_mask_hexagon_clips_corners():
    res = simulate_tof(wall(2.0), TofConfig(mask_shape="hexagon", mask_half_width=1.0,
                                            mask_half_height=1.0), np.random.default_rng(0))
    assert res.reason[0, 0] == tof_mod.OUTSIDE_MASK and res.reason[-1, -1] == 4
    assert res.reason[H // 2, 0] == 0 and res.reason[0, W // 2] == 0
    with pytest.raises(ValueError, match="mask_shape"):
        simulate_tof(wall(2.0), TofConfig(mask_shape="circle"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="conf_amplitude_low"):
        simulate_tof(wall(2.0), TofConfig(conf_amplitude_low=0.1), np.random.default_rng(0))


def test_no_surface_and_reason_counts():
    v = glass_view()
    v.primary = select(np.arange(W)[None, :].repeat(H, 0) < 4, miss(), v.primary)
    res = simulate_tof(v, no_mask(), np.random.default_rng(0))
    assert np.all(res.reason[:, :4] == tof_mod.NO_SURFACE)
    counts = reason_counts(res.reason)
    assert list(counts) == list(tof_mod.REASON_NAMES)
    assert sum(counts.values()) == H * W and counts["no_surface"] == 4 * H


def test_tof_reproducible():
    v = glass_view()
    a = simulate_tof(v, TofConfig(), np.random.default_rng(7))
    b = simulate_tof(v, TofConfig(), np.random.default_rng(7))
    for f in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))


# ----------------------------------------------------------------------------- RGB


def quiet_rgb(**kw) -> RgbConfig:
    """Fixed exposure, no noise, no jitter: comparisons between renders are exact."""
    base = dict(auto_exposure=False, exposure=1.0, exposure_jitter=0.0, white_balance_jitter=0.0,
                read_noise=0.0, full_well=0.0, vignetting=0.0)
    base.update(kw)
    return RgbConfig(**base)


def test_rgb_shape_dtype_and_reproducible():
    v = glass_view()
    a = render_rgb(v, RgbConfig(), np.random.default_rng(0))
    b = render_rgb(v, RgbConfig(), np.random.default_rng(0))
    c = render_rgb(v, RgbConfig(), np.random.default_rng(1))
    assert a.shape == (H, W, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 40 < a.mean() < 200  # auto-exposure lands in a plausible range


def test_rgb_textures_stable_and_fade_with_distance():
    v = floor("floor_tile_matte", h=48, w=64)
    a = render_rgb(v, quiet_rgb(), np.random.default_rng(0))
    b = render_rgb(v, quiet_rgb(), np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)  # no jitter, no noise: seeds do not matter
    flat = render_rgb(v, quiet_rgb(texture_contrast=0.0), np.random.default_rng(0))
    diff = np.abs(a.astype(int) - flat.astype(int)).max(axis=-1)
    depth = v.primary.depth
    near = (v.primary.cls == 0) & (depth < 1.2)
    far = (v.primary.cls == 0) & (depth > 3.0)
    assert diff[near].max() > 12  # tiles and grout up close
    assert diff[far].mean() < 0.5 * diff[near].mean()  # sub-pixel detail fades, no speckle


def test_rgb_light_budget_keeps_brightness():
    v = floor("floor_tile_matte")
    v.lights = [Light(position=np.array([x, -1.5, z], np.float32), intensity=1.0)
                for x in (-1.0, 1.0) for z in (1.0, 3.0, 6.0)]
    full = render_rgb(v, quiet_rgb(max_lights=0), np.random.default_rng(0)).astype(float)
    few = render_rgb(v, quiet_rgb(max_lights=2), np.random.default_rng(0)).astype(float)
    assert not np.array_equal(full, few)
    assert few.mean() == pytest.approx(full.mean(), rel=0.1)


def test_rgb_polished_floor_highlight():
    light = [Light(position=np.array([0.0, -1.5, 8.0], np.float32), intensity=6.0)]
    cfg = quiet_rgb(exposure=2.0)
    imgs = {}
    for m in ("floor_tile_polished", "floor_tile_matte"):
        v = floor(m)
        v.lights = light
        img = render_rgb(v, cfg, np.random.default_rng(0)).astype(float)
        imgs[m] = img[v.primary.cls == 0].mean(axis=-1)
    assert imgs["floor_tile_polished"].max() > imgs["floor_tile_matte"].max() + 60


def test_rgb_glass_shows_behind_tinted():
    cfg = quiet_rgb()
    v = glass_view(1.0, 3.0, "glass_tinted", tilt=0.4)
    img = render_rgb(v, cfg, np.random.default_rng(0)).astype(float)
    g = img[H // 2 - 3:H // 2 + 3, 4:8].reshape(-1, 3).mean(0)
    plain = img[H // 2 - 3:H // 2 + 3, -8:-4].reshape(-1, 3).mean(0)
    assert plain.min() > 60 and g.min() > 20  # the wall shows through, darker
    assert g.sum() < plain.sum()
    assert g[0] / g[1] < 0.93 * plain[0] / plain[1]  # tint (0.55, 0.70, 0.70) lowers red
    # with the wall removed behind the glass, the glass pixels go (nearly) dark
    v.behind = miss()
    dark = render_rgb(v, cfg, np.random.default_rng(0)).astype(float)
    assert dark[H // 2 - 3:H // 2 + 3, 4:8].mean() < 0.6 * g.mean()


def test_rgb_glass_reflection_grows_at_grazing_angles():
    cfg = quiet_rgb()
    v = glass_view(1.0, 3.0, "glass_clear", tilt=0.4)
    v.behind = miss()
    lights = [Light(position=np.array([0.0, 0.0, -50.0], np.float32), intensity=0.0)]
    v.lights = lights  # no highlight: only the Fresnel reflection of the scene mean
    base = render_rgb(v, cfg, np.random.default_rng(0)).astype(float)[H // 2, 6]
    v2 = glass_view(1.0, 3.0, "glass_clear", tilt=4.0)
    v2.behind, v2.lights = miss(), lights
    grazing = render_rgb(v2, cfg, np.random.default_rng(0)).astype(float)[H // 2, 6]
    assert grazing.mean() > base.mean() + 5


# ----------------------------------------------------------------------------- teacher


def step_view(h=48, w=64) -> View:
    ray = rays(h, w, F * 2)
    near = plane(ray, (0, 0, 1), 1.5, "wall_paint_white")
    far = plane(ray, (0.2, 0.1, 1), 4.0, "wall_paint_beige", obj=1)
    m = np.zeros((h, w), bool)
    m[:, : w // 3] = True
    return view(select(m, near, far))


def away_from_edges(h=48, w=64, margin=4) -> np.ndarray:
    keep = np.ones((h, w), bool)
    keep[:, w // 3 - margin: w // 3 + margin] = False
    return keep


def test_teacher_relative_depth_scale_and_spread():
    v = step_view()
    keep = away_from_edges()
    medians = []
    for seed in range(3):
        raw = predict(v, TeacherSimConfig(), np.random.default_rng(seed))
        assert raw.dtype == np.float32 and np.all(np.isfinite(raw)) and np.all(raw > 0)
        ratio = raw[keep] / v.primary.depth[keep]
        med = np.median(ratio)
        medians.append(med)
        assert 0.3 <= med <= 3.0 * 1.3
        assert np.std(np.log(ratio / med)) < 0.15  # smooth error field, ~7 %
        assert np.abs(np.log(ratio / med)).max() < 0.4
    assert np.ptp(np.log(medians)) > 0.05  # the scale is unknown and changes per frame
    # edges are blurred: intermediate values appear between the two depths
    raw = predict(v, TeacherSimConfig(error_amplitude=0.0, edge_blur=0.05),
                  np.random.default_rng(0))
    r = raw[24] / np.median(raw[24, :10] / v.primary.depth[24, :10])
    assert np.any((r > 1.8) & (r < 3.5))


def test_teacher_relative_disparity_affine_in_inverse_depth():
    cfg = TeacherSimConfig(kind="relative_disparity", scale_min=2.0, scale_max=20.0,
                           shift_min=0.1, shift_max=0.3)
    v = step_view()
    keep = away_from_edges()
    raw = SimulatedTeacher(cfg)(v, np.random.default_rng(5))
    assert np.all(raw > 0) and np.all(np.isfinite(raw))
    inv = 1.0 / v.primary.depth[keep]
    a, b = np.polyfit(inv, raw[keep], 1)
    assert a > 0 and b > 0  # positive scale and the positive shift
    resid = raw[keep] - (a * inv + b)
    assert np.abs(resid / raw[keep]).max() < 0.3
    assert np.std(resid / raw[keep]) < 0.1
    # without the error field the fit is exact away from edges
    cfg0 = dataclasses.replace(cfg, error_amplitude=0.0)
    raw0 = predict(v, cfg0, np.random.default_rng(5))
    a0, b0 = np.polyfit(inv, raw0[keep], 1)
    np.testing.assert_allclose(raw0[keep], a0 * inv + b0, rtol=1e-3)
    assert 0.1 <= b0 / a0 <= 0.3  # t = s * U(shift_min, shift_max)


@pytest.mark.parametrize("prob", [0.0, 1.0])
def test_teacher_glass_mistakes(prob):
    cfg = TeacherSimConfig(glass_mistake_prob=prob, glass_blend_min=1.0, glass_blend_max=1.0,
                           error_amplitude=0.0)
    v = glass_view(1.0, 3.0)
    raw = predict(v, cfg, np.random.default_rng(0))
    wall_px = (slice(None), slice(W - 8, W))
    scale = np.median(raw[wall_px] / v.primary.depth[wall_px])
    glass_px = (slice(None), slice(2, W // 2 - 4))
    expect = v.behind.depth if prob == 1.0 else v.primary.depth
    np.testing.assert_allclose(raw[glass_px] / scale, expect[glass_px], rtol=0.02)


def test_teacher_misses_far_and_reproducible():
    v = glass_view()
    v.primary = select(np.arange(W)[None, :].repeat(H, 0) >= W - 3, miss(), v.primary)
    cfg = TeacherSimConfig(error_amplitude=0.0)
    raw = predict(v, cfg, np.random.default_rng(1))
    assert np.all(np.isfinite(raw))
    assert raw[:, -1].min() > 4 * raw[:, W // 2 + 4].max()  # far value beats the 3 m wall
    np.testing.assert_array_equal(raw, predict(v, cfg, np.random.default_rng(1)))
    with pytest.raises(ValueError, match="kind"):
        predict(v, TeacherSimConfig(kind="metric"), np.random.default_rng(0))
