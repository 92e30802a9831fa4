"""The glass rule's geometry: a pane stands on the floor, and its floor line is in the image.

Depth models see through glass (half of the simulated teacher's panes come out as the
surface behind them) and the ToF gets no return from it. Where the labels say glass, the
pane's foot on the ground plane (the first floor pixel below the lowest glass pixel of a
column) fixes where the pane is. The runtime's ``glass_contact`` safeguard gives glass
pixels that depth as learned depth, and glass-aware training targets
(``dataset.hybrid.glass_contact``) replace the teacher's see-through depth with it, so the
training targets and the robot use one rule. NumPy only (the runtime imports it).
"""

from __future__ import annotations

import numpy as np

from distill.core.classes import FLOOR, GLASS, WALL

# the glass rule: the least |cos| between a fitted pane's normal and the line of sight (75
# degrees); a pane seen more edge-on than that takes the plane facing the camera
EDGE_ON_COS = 0.26


class GroundRays:
    """What the glass rule needs of a grid's rays, computed once per intrinsics: per pixel,
    the point (x, y relative to the camera, base frame) where the ray half-way between its
    row and the row above meets the floor (base ``z = 0``; NaN where that ray does not point
    down), and its own ray's horizontal components (base-frame metres per metre of depth)."""

    def __init__(self, dirs: np.ndarray, origin: np.ndarray, shape: tuple[int, int]):
        h, w = shape
        rays = np.asarray(dirs, np.float64).reshape(h, w, 3)
        half = rays.copy()
        half[1:] = 0.5 * (rays[1:] + rays[:-1])
        down = half[..., 2] < -1e-6
        t = np.where(down, -float(origin[2]) / np.where(down, half[..., 2], -1.0), np.nan)
        self.foot = (t[..., None] * half[..., :2]).astype(np.float32)      # (h, w, 2)
        self.reach = np.where(down, np.hypot(self.foot[..., 0], self.foot[..., 1]),
                              0.0).astype(np.float32)
        self.dx = rays[..., 0].astype(np.float32)
        self.dy = rays[..., 1].astype(np.float32)
        self.horizontal = np.hypot(self.dx, self.dy)


def glass_contact_depth(labels: np.ndarray, ground: GroundRays, allowed: np.ndarray,
                        max_reach: float = np.inf, span: int = 4,
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """Depth for the ``allowed`` glass pixels from where their pane meets the floor.

    Depth models see through glass (half of the teacher's panes come out as the surface
    behind them) and the ToF has no return from it, but a pane stands on the floor and the
    floor line is in the image: per image column, the first floor pixel below the lowest
    glass pixel (with only glass or wall, a frame or a sill, between them) gives the pane's
    foot on the ground plane. The pane is the vertical plane through the least-squares
    line of the feet found within ``span`` columns to either side, and every glass pixel of
    the column gets the depth at which its ray meets that plane. With fewer than 3 feet, or
    a pane seen within 15 degrees of edge-on, the column takes the plane facing the camera
    through its own foot (``span=0``: always). A pane along a corridor, seen obliquely by a
    pitched camera, is not that plane: putting its pixels at their foot's horizontal range
    brought them 2.2 % (4.4 cm) nearer than the truth in the median on the glass corridor;
    through the fitted plane the median error is under 0.5 %. Columns whose floor line is
    hidden (a person in front, the pane's foot out of view), and pixels whose foot or point
    on the pane is ``max_reach`` or more away horizontally (rays nearly parallel to the
    plane among them), keep what they had. Returns (depth, mask) on the grid, or None when
    no column qualifies."""
    h, w = labels.shape
    glass = labels == GLASS
    has = glass.any(0)
    if not has.any():
        return None
    # whole-grid passes, one comparison each (a lookup table or per-column indexing costs
    # several times more: this runs inside the runtime's 3 ms)
    rows = np.arange(1, h + 1, dtype=np.int16)[:, None]        # 1-based; 0: no glass
    lowest = (glass * rows).max(0)                             # the lowest glass row
    below = rows > lowest
    # below the lowest glass pixel (only glass or wall between, a frame or a sill) the
    # first other pixel must be floor: rows below the lowest glass row hold no glass
    first = np.where(below & (labels != WALL), rows, np.int16(h + 1)).min(0)
    cols = np.arange(w)
    at = np.minimum(first, h) - 1
    ok = has & (first <= h) & (labels[at, cols] == FLOOR)
    reach = np.where(ok, ground.reach[at, cols], 0.0)
    ok &= (reach > 0) & (reach < max_reach)
    if not ok.any():
        return None
    foot = np.where(ok[:, None], ground.foot[at, cols], 0.0).astype(np.float64)  # (w, 2)
    # the pane's line on the floor: a least-squares line through the feet found within
    # span columns to either side (window sums from cumulative sums, O(w)); the feet step
    # with the rows of the floor line, and the fit averages the steps out. Few, whole-row
    # NumPy calls: each costs more than its arithmetic here.
    terms = np.concatenate([ok[:, None], foot, foot[:, :1] * foot, foot[:, 1:] * foot[:, 1:]],
                           1)                                   # n, x, y, xx, xy, yy
    c = np.zeros((w + 1, 6))
    np.cumsum(terms, 0, out=c[1:])
    win = c[np.minimum(cols + span, w - 1) + 1] - c[np.maximum(cols - span, 0)]
    count = win[:, 0]
    m = win[:, 1:] / np.maximum(count, 1.0)[:, None]            # means of x, y, xx, xy, yy
    cxx, cxy, cyy = m[:, 2] - m[:, 0] ** 2, m[:, 3] - m[:, 0] * m[:, 1], m[:, 4] - m[:, 1] ** 2
    # the normal is the eigenvector of the smaller eigenvalue of the feet's covariance
    angle = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)             # the line's direction
    normal = np.stack([-np.sin(angle), np.cos(angle)], 1)
    # too few feet, or a pane seen edge-on (its normal within 15 degrees of square to the
    # line of sight, where a foot's error swings the plane): the plane facing the camera
    # through the column's own foot
    bearing = foot / np.maximum(reach, 1e-6)[:, None]
    facing = (count < 3) | (cxx + cyy < 1e-8) | \
        (np.abs((normal * bearing).sum(1)) < EDGE_ON_COS)
    normal = np.where(facing[:, None], bearing, normal).astype(np.float32)
    centre = np.where(facing[:, None], foot, m[:, :2])
    offset = (centre * normal).sum(1).astype(np.float32)        # plane: p . n = offset
    along = ground.dx * normal[:, 0]                            # the ray's metres along n
    along += ground.dy * normal[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = offset / along
        ranged = depth * ground.horizontal                     # NaN, inf, < 0: not taken
    mask = glass & ok[None, :]
    mask &= allowed
    mask &= (ranged > 0) & (ranged < max_reach)
    return depth, mask


def camera_ground(K: np.ndarray, shape: tuple[int, int], T_base_camera: np.ndarray
                  ) -> GroundRays:
    """:class:`GroundRays` of a camera's full pixel grid (``shape`` (h, w), intrinsics ``K``,
    base-from-camera transform ``T_base_camera``; optical frame x right, y down, z forward)."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    K = np.asarray(K, np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)],
                    -1).reshape(-1, 3)
    T = np.asarray(T_base_camera, np.float64)
    return GroundRays(rays @ T[:3, :3].T, T[:3, 3], shape)
