"""A *simulated* monocular depth teacher (stands in for DA3 / Depth Anything; not a model).

It turns the true depth of a view into what such a foundation model would output, with the
errors that matter for distillation and for the runtime's scale calibration:

- an unknown per-frame scale ``s`` (log-uniform in [scale_min, scale_max]) and, for
  disparity, an unknown shift ``t = s * u`` with ``u`` uniform in [shift_min, shift_max] 1/m;
- a smooth low-frequency multiplicative error field ``exp(e(u, v))``: coarse Gaussian grids
  upsampled with bicubic interpolation, total log-std ``error_amplitude``;
- blurred depth edges: near discontinuities the log-depth is blended with a Gaussian-blurred
  copy of itself;
- glass mistakes: for each glass object, with probability ``glass_mistake_prob``, its pixels
  predict a blend ``(1 - b) * d_glass + b * d_behind``, ``b`` uniform in
  [glass_blend_min, glass_blend_max];
- misses (infinite depth) become ``far_depth``.

Outputs: ``relative_depth``: raw = s * d_err; ``relative_disparity``: raw = s / d_err + t.
The truth is ``view.primary.depth`` (the glass surface where there is glass). Raw is finite,
positive float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from distill.core.errors import InputError
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.surface import View

KINDS = ("relative_depth", "relative_disparity")


@dataclass
class TeacherSimConfig:
    """Simulated teacher constants (``conf/teacher_sim/relative_depth.yaml`` holds these)."""

    kind: str = "relative_depth"  # relative_depth | relative_disparity
    scale_min: float = 0.3  # per-frame scale s, log-uniform in [scale_min, scale_max]
    scale_max: float = 3.0
    shift_min: float = 0.0  # disparity shift t = s * U(shift_min, shift_max), 1/m (disparity)
    shift_max: float = 0.0
    error_amplitude: float = 0.07  # log-std of the smooth multiplicative error field
    error_grids: tuple[int, ...] = (2, 4)  # rows of each coarse grid (columns follow W / H)
    edge_threshold: float = 0.1  # log-depth jump over a 3x3 window that marks an edge
    edge_blur: float = 0.008  # Gaussian sigma of the edge blur, fraction of image width
    glass_mistake_prob: float = 0.5  # per glass object: predict (towards) the behind surface
    glass_blend_min: float = 0.5  # blend b towards the behind depth of a mistaken object
    glass_blend_max: float = 1.0
    far_depth: float = 20.0  # metres given to misses (and to glass with nothing behind)
    min_depth: float = 0.05  # metres; truth is clipped below this


def _check(cfg: TeacherSimConfig) -> None:
    if cfg.kind not in KINDS:
        raise InputError(f"teacher_sim.kind: expected one of {KINDS}, got {cfg.kind!r}")
    if not 0 < cfg.scale_min <= cfg.scale_max:
        raise InputError(f"teacher_sim: need 0 < scale_min <= scale_max, got "
                         f"{cfg.scale_min}, {cfg.scale_max}")
    if cfg.kind == "relative_disparity" and cfg.shift_min < 0:
        raise InputError(f"teacher_sim.shift_min must be >= 0 (raw disparity stays positive), "
                         f"got {cfg.shift_min}")


def _error_field(h: int, w: int, cfg: TeacherSimConfig, rng: np.random.Generator):
    """Smooth log-error field (H, W) float32 with total std about ``error_amplitude``."""
    field = np.zeros((h, w), np.float32)
    grids = tuple(cfg.error_grids)
    if not grids or cfg.error_amplitude == 0:
        return field
    amp = cfg.error_amplitude / np.sqrt(len(grids))
    for rows in grids:
        rows = max(int(rows), 1)
        cols = max(int(round(rows * w / h)), 1)
        coarse = rng.standard_normal((rows + 1, cols + 1)).astype(np.float32) * np.float32(amp)
        field += cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return field


def predict(view: View, cfg: TeacherSimConfig, rng: np.random.Generator) -> np.ndarray:
    """Raw simulated teacher output (H, W) float32 for one view (pure in view, cfg, rng)."""
    _check(cfg)
    prim, behind = view.primary, view.behind
    h, w = prim.depth.shape

    depth = np.where(np.isfinite(prim.depth), prim.depth, cfg.far_depth).astype(np.float32)
    depth = np.maximum(depth, np.float32(cfg.min_depth))

    # glass mistakes, decided per glass object (sorted ids: reproducible draw order)
    p_mat = np.maximum(prim.material, 0)
    glass = (prim.material >= 0) & TABLE.transparent[p_mat]
    ids = np.unique(prim.obj[glass])
    draws = rng.random(len(ids))
    blends = rng.uniform(cfg.glass_blend_min, cfg.glass_blend_max, len(ids))
    if len(ids):
        behind_depth = np.where(np.isfinite(behind.depth), behind.depth, cfg.far_depth)
        behind_depth = np.maximum(behind_depth, cfg.min_depth).astype(np.float32)
        blend = np.zeros((h, w), np.float32)
        for obj, draw, b in zip(ids, draws, blends, strict=True):
            if draw < cfg.glass_mistake_prob:
                blend[glass & (prim.obj == obj)] = b
        depth = (1.0 - blend) * depth + blend * behind_depth
    return predict_from_depth(depth, cfg, rng, checked=True)


def predict_from_depth(depth: np.ndarray, cfg: TeacherSimConfig, rng: np.random.Generator,
                       checked: bool = False) -> np.ndarray:
    """The teacher's errors on a depth map alone (no glass mistakes: those need the view's
    surface behind the glass). Used by :func:`predict` after its glass step, and by
    ``distill label teacher=sim`` on stored true depth (0 = no return -> ``far_depth``)."""
    if not checked:
        _check(cfg)
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, cfg.far_depth)
        depth = np.maximum(depth, np.float32(cfg.min_depth)).astype(np.float32)
    h, w = depth.shape
    log_d = np.log(depth)
    # blurred edges: blend a blurred copy of the log-depth in near discontinuities
    sigma = max(cfg.edge_blur * w, 1e-3)
    blurred = cv2.GaussianBlur(log_d, (0, 0), sigma)
    kernel = np.ones((3, 3), np.uint8)
    jump = cv2.dilate(log_d, kernel) - cv2.erode(log_d, kernel)
    edge = (jump > cfg.edge_threshold).astype(np.float32)
    weight = np.minimum(cv2.GaussianBlur(edge, (0, 0), sigma) * 2.0, 1.0)
    log_d = log_d + weight * (blurred - log_d)

    log_d += _error_field(h, w, cfg, rng)
    scale = float(np.exp(rng.uniform(np.log(cfg.scale_min), np.log(cfg.scale_max))))
    shift = scale * float(rng.uniform(cfg.shift_min, cfg.shift_max))
    if cfg.kind == "relative_depth":
        raw = scale * np.exp(log_d)
    else:
        raw = scale * np.exp(-log_d) + shift
    return raw.astype(np.float32)


class SimulatedTeacher:
    """Class wrapper: ``SimulatedTeacher(cfg)(view, rng)``; ``kind`` as in dataset.yaml."""

    def __init__(self, cfg: TeacherSimConfig | None = None):
        self.cfg = cfg or TeacherSimConfig()
        _check(self.cfg)
        self.kind = self.cfg.kind

    def __call__(self, view: View, rng: np.random.Generator) -> np.ndarray:
        return predict(view, self.cfg, rng)
