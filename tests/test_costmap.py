"""The Nav2-style rolling local costmap: inflation, OccupancyGrid values, clearing/marking."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from distill.core.errors import InputError
from distill.runtime import costmap as costmap_mod
from distill.runtime.costmap import (
    FREE_SPACE,
    INSCRIBED,
    LETHAL,
    NO_CLASS,
    NO_INFORMATION,
    SENSOR_DEPTH,
    SENSOR_LIDAR,
    CostmapConfig,
    Observation,
    RollingCostmap,
    bresenham,
    bresenham_rays,
    cost_table,
    inflation_costs,
    to_occupancy_grid,
)

_RADIUS_EPS = 1e-9  # cells: the reference wavefront's tolerance on distances between sources
_NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def inflation_costs_wavefront(lethal: np.ndarray, resolution: float,
                              inscribed_radius: float, inflation_radius: float,
                              cost_scaling_factor: float) -> np.ndarray:
    """The costs of ``inflation_costs`` from a wavefront out of the lethal cells.

    A reference for the tests (pure Python, slow). As in Nav2 each queued cell
    carries its source obstacle cell, its distance is the true Euclidean distance to that
    source, and cells pop in order of distance. Nav2 queues 4 neighbours and keeps only the
    first (nearest) source to reach a cell; that is not exact, because a source's discrete
    Voronoi region need not be connected (on random 5 % grids some cells miss their nearest
    obstacle). Here a cell queues its 8 neighbours with every source that is within one cell of
    its best distance so far, which is exact: if ``s`` is nearest to ``p``, the segment s-p lies
    in the (convex) Voronoi cell of ``s``; every cell of the 8-connected Bresenham line s-p is
    within 0.5 cell of that segment, hence at most 0.5 + 0.5 = 1 cell farther from ``s`` than
    from its own nearest source, so ``s`` travels the whole line to ``p``.
    """
    m = np.asarray(lethal, bool)
    h, w = m.shape
    out = np.zeros(m.shape, np.uint8)
    sources = np.flatnonzero(m)
    if sources.size == 0:
        return out
    lut, max_sq = cost_table(resolution, inscribed_radius, inflation_radius,
                             cost_scaling_factor)
    reach_sq = (math.sqrt(max_sq) + 1.0) ** 2 + _RADIUS_EPS  # farther cells never matter
    big = 1 << 62
    best = [big] * (h * w)
    done: set[tuple[int, int]] = set()
    heap = [(0, int(s), int(s)) for s in sources]
    heapq.heapify(heap)

    def wanted(sq: int, b: int) -> bool:
        return b == big or math.sqrt(sq) <= math.sqrt(b) + 1.0 + _RADIUS_EPS

    while heap:
        sq, idx, src = heapq.heappop(heap)
        if (idx, src) in done or not wanted(sq, best[idx]):
            continue
        done.add((idx, src))
        best[idx] = min(best[idx], sq)
        r, c = divmod(idx, w)
        sr, sc = divmod(src, w)
        for dr, dc in _NEIGHBOURS:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < h and 0 <= nc < w):
                continue
            nidx = nr * w + nc
            nsq = (nr - sr) ** 2 + (nc - sc) ** 2
            if nsq > reach_sq or (nidx, src) in done or not wanted(nsq, best[nidx]):
                continue
            heapq.heappush(heap, (nsq, nidx, src))
    sq_map = np.minimum(np.asarray(best, np.int64), max_sq + 1).reshape(h, w)
    return lut[sq_map]


NAV2 = dict(resolution=0.05, inscribed_radius=0.2, inflation_radius=0.55,
            cost_scaling_factor=10.0)
# the robot sits at the centre of its cell, away from cell edges
RX, RY = 0.025, 0.025


def lethal_cells(cmap: RollingCostmap) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in np.argwhere(cmap.layer == LETHAL)}


def cell_of(cmap: RollingCostmap, x: float, y: float) -> tuple[int, int]:
    rows, cols, inside = cmap.world_to_cell(np.array([[x, y]]))
    assert inside[0]
    return int(rows[0]), int(cols[0])


# --- inflation --------------------------------------------------------------------------------


@pytest.mark.parametrize("inflate", [inflation_costs, inflation_costs_wavefront])
def test_inflation_cost_values_by_hand(inflate):
    m = np.zeros((30, 30), bool)
    m[15, 15] = True
    c = inflate(m, **NAV2)
    assert c.dtype == np.uint8
    assert c[15, 15] == 254  # d = 0
    assert c[15, 16] == 253  # 0.05 m
    assert c[15, 19] == 253  # d = 4 cells = 0.20 m = inscribed radius (inclusive)
    assert c[15, 20] == 152  # 0.25 m: 252 * exp(-10 * 0.05) = 152.85
    assert c[11, 12] == 152  # (3, 4) cells: the same 0.25 m
    assert c[21, 15] == 92  # 0.30 m: 252 * exp(-1) = 92.70
    assert c[20, 20] == 54  # sqrt(50) * 0.05 = 0.3536 m: 252 * exp(-1.5355) = 54.27
    assert c[15, 4] == 7  # 11 cells = 0.55 m = inflation radius: 252 * exp(-3.5) = 7.61
    assert c[15, 3] == 0  # 12 cells: beyond the inflation radius
    assert c[16, 26] == 0  # sqrt(122) cells = 0.552 m: just beyond
    assert c[0, 0] == 0
    inner = c[1:, 1:]  # rows/cols 1..29, symmetric about (15, 15)
    assert np.array_equal(inner, inner.T) and np.array_equal(inner, inner[::-1, ::-1])


def test_inflation_hand_values_for_the_diagonal():
    # (3, 3) cells = 0.2121 m > 0.2 m inscribed: 252 * exp(-10 * 0.01213) = 223.2
    m = np.zeros((9, 9), bool)
    m[0, 0] = True
    assert inflation_costs(m, **NAV2)[3, 3] == 223
    assert inflation_costs(m, **NAV2)[2, 3] == 253  # sqrt(13) * 0.05 = 0.180 m


def nav2_transcription(lethal, resolution, inscribed_radius, inflation_radius,
                       cost_scaling_factor):
    """Nav2's inflation rules transcribed cell by cell (nav2_costmap_2d: the cost of a cell
    from its nearest lethal cell, found here by brute force):

    - ``Costmap2D::cellDistance(r)`` = ``max(0, ceil(r / resolution))`` cells;
    - ``InflationLayer::enqueue``: a cell is inflated only if ``hypot(dx, dy) <=
      cell_inflation_radius_``;
    - ``InflationLayer::computeCost(distance)``: 254 at 0; 253 if ``distance * resolution <=
      inscribed_radius``; else ``(unsigned char)(252 * exp(-k * (distance * resolution -
      inscribed_radius)))``.
    """
    h, w = lethal.shape
    src = np.argwhere(lethal)
    cell_radius = int(max(0.0, math.ceil(inflation_radius / resolution)))
    out = np.zeros((h, w), np.uint8)
    for r in range(h):
        for c in range(w):
            if not len(src):
                continue
            distance = min(math.hypot(r - sr, c - sc) for sr, sc in src)
            if distance > cell_radius:
                continue
            if distance == 0:
                cost = 254
            elif distance * resolution <= inscribed_radius:
                cost = 253
            else:
                factor = math.exp(-1.0 * cost_scaling_factor
                                  * (distance * resolution - inscribed_radius))
                cost = int(252 * factor)
            out[r, c] = cost
    return out


NON_DEFAULT = [
    # a whole-number inscribed radius whose product comes out above it (6 * 0.05 > 0.30)
    dict(resolution=0.05, inscribed_radius=0.3, inflation_radius=0.55, cost_scaling_factor=10.0),
    dict(resolution=0.05, inscribed_radius=0.35, inflation_radius=0.6, cost_scaling_factor=5.0),
    dict(resolution=0.05, inscribed_radius=0.15, inflation_radius=0.45, cost_scaling_factor=3.0),
    # an inflation radius between rings: Nav2 inflates out to ceil(r / res) cells
    dict(resolution=0.05, inscribed_radius=0.2, inflation_radius=0.53, cost_scaling_factor=10.0),
    dict(resolution=0.1, inscribed_radius=0.3, inflation_radius=0.75, cost_scaling_factor=2.0),
    dict(resolution=0.025, inscribed_radius=0.175, inflation_radius=0.33,
         cost_scaling_factor=8.0),
]


def test_inflation_matches_the_nav2_repros():
    """The two settings the review reproduced: the ring 6 cells out at a 0.30 m inscribed
    radius is 251 (6 * 0.05 > 0.30 in double precision), and at a 0.53 m inflation radius
    the ring 11 cells out (0.55 m) still gets 252 * exp(-10 * 0.35) = 7."""
    m = np.zeros((120, 120), bool)
    m[60, 60] = True
    assert inflation_costs(m, 0.05, 0.3, 0.55, 10.0)[60, 66] == 251
    assert inflation_costs(m, 0.05, 0.2, 0.53, 10.0)[60, 71] == 7
    assert inflation_costs(m, 0.05, 0.2, 0.53, 10.0)[60, 72] == 0


@pytest.mark.parametrize("params", NON_DEFAULT)
def test_inflation_equals_a_transcription_of_nav2_at_non_default_settings(params):
    rng = np.random.default_rng(11)
    m = rng.random((36, 36)) < 0.01
    m[18, 18] = True
    want = nav2_transcription(m, **params)
    assert np.array_equal(inflation_costs(m, **params), want)
    assert np.array_equal(inflation_costs_wavefront(m, **params), want)


@pytest.mark.parametrize("params", [NAV2, dict(resolution=0.1, inscribed_radius=0.25,
                                                inflation_radius=1.0, cost_scaling_factor=3.0)])
def test_edt_inflation_equals_wavefront_and_brute_force_on_random_grids(params):
    rng = np.random.default_rng(7)
    lut_checked = False
    for _ in range(4):
        m = rng.random((60, 60)) < 0.05
        edt = inflation_costs(m, **params)
        assert np.array_equal(edt, inflation_costs_wavefront(m, **params))
        if not lut_checked:  # brute force nearest distance, Nav2's rules written out
            assert np.array_equal(edt, nav2_transcription(m, **params))
            lut_checked = True
    empty = np.zeros((8, 8), bool)
    assert not inflation_costs(empty, **params).any()
    assert not inflation_costs_wavefront(empty, **params).any()


# --- OccupancyGrid ----------------------------------------------------------------------------


def test_occupancy_grid_values():
    c = np.array([[0, 1, 126, 252], [253, 254, 255, 2]], np.uint8)
    assert to_occupancy_grid(c).tolist() == [[0, 1, 49, 98], [99, 100, -1, 1]]
    assert to_occupancy_grid(c).dtype == np.int8
    with pytest.raises(ValueError, match="uint8"):
        to_occupancy_grid(c.astype(np.int32))


def test_occupancy_grid_message_is_row_major_from_the_origin_corner():
    cfg = CostmapConfig(width_cells=40, height_cells=30)
    cmap = RollingCostmap(cfg, (RX, RY))
    cmap.mark(np.array([[RX + 0.5, RY + 0.25]]), (RX, RY))
    msg = cmap.occupancy_grid()
    info = msg["info"]
    assert (info["width"], info["height"], info["resolution"]) == (40, 30, 0.05)
    # robot cell (15, 20) covers [0, 0.05): the corner of cell (0, 0) is 20 / 15 cells back
    assert info["origin_x"] == pytest.approx(-1.0) and info["origin_y"] == pytest.approx(-0.75)
    r, c = cell_of(cmap, RX + 0.5, RY + 0.25)
    assert (r, c) == (20, 30)
    assert msg["data"].dtype == np.int8 and msg["data"].shape == (1200,)
    assert msg["data"][r * 40 + c] == 100 and msg["data"][c * 30 + r] != 100
    assert np.array_equal(msg["data"].reshape(30, 40), to_occupancy_grid(cmap.costs()))


# --- ray traversal ----------------------------------------------------------------------------


def test_bresenham_by_hand():
    assert bresenham(0, 0, 2, 5).tolist() == [[0, 0], [0, 1], [1, 2], [1, 3], [2, 4], [2, 5]]
    assert bresenham(3, 3, 3, 3).tolist() == [[3, 3]]
    assert bresenham(0, 0, -3, 0).tolist() == [[0, 0], [-1, 0], [-2, 0], [-3, 0]]
    assert bresenham(0, 0, 2, -2).tolist() == [[0, 0], [1, -1], [2, -2]]


def test_vectorised_rays_equal_the_loop():
    rng = np.random.default_rng(3)
    n = 400
    r0, c0 = rng.integers(-20, 20, n), rng.integers(-20, 20, n)
    r1, c1 = r0 + rng.integers(-40, 41, n), c0 + rng.integers(-40, 41, n)
    r1[:5], c1[:5] = r0[:5], c0[:5]  # zero-length rays
    ray, rows, cols = bresenham_rays(r0, c0, r1, c1)
    for i in range(n):
        got = np.stack([rows[ray == i], cols[ray == i]], 1)
        assert np.array_equal(got, bresenham(r0[i], c0[i], r1[i], c1[i])), i


# --- obstacle layer ---------------------------------------------------------------------------


def test_marking_respects_obstacle_max_range():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    pts = np.array([[RX + 2.4, RY], [RX, RY + 2.6], [RX - 2.45, RY]])
    cmap.update((RX, RY), [Observation((RX, RY), pts, [True, True, True])])
    assert lethal_cells(cmap) == {cell_of(cmap, RX + 2.4, RY), cell_of(cmap, RX - 2.45, RY)}
    assert cmap.stats["points_marked"] == 2 and cmap.stats["points_beyond_range"] == 1


def test_clearing_frees_the_ray_and_its_end_cell_and_marking_puts_a_hit_back():
    cmap = RollingCostmap(CostmapConfig(track_unknown=True), (RX, RY))
    assert (cmap.layer == NO_INFORMATION).all()
    end = (RX + 1.2, RY + 0.7)
    cmap.clear_rays((RX, RY), [end], [True])
    r0, c0 = cmap.centre_cell
    line = bresenham(r0, c0, *cell_of(cmap, *end))
    freed = {(int(r), int(c)) for r, c in np.argwhere(cmap.layer == 0)}
    assert freed == {(int(r), int(c)) for r, c in line}   # Nav2's bresenham2D: the last too
    cmap.update((RX, RY), [Observation((RX, RY), [end], [True])])
    assert lethal_cells(cmap) == {tuple(int(v) for v in line[-1])}   # marked after clearing
    # a hit beyond the marking range clears its own cell, an earlier mark there included
    far = (RX + 2.7, RY)
    cmap.mark([far], (RX + 1.0, RY))            # seen closer, from elsewhere
    assert cell_of(cmap, *far) in lethal_cells(cmap)
    cmap.update((RX, RY), [Observation((RX, RY), [far], [True])])
    assert cell_of(cmap, *far) not in lethal_cells(cmap)
    assert cmap.stats["rays_cleared"] == 3


def test_a_hit_beyond_raytrace_range_is_cleared_to_the_clip_only():
    cfg = CostmapConfig(width_cells=200, height_cells=200, track_unknown=True)
    cmap = RollingCostmap(cfg, (RX, RY))
    cmap.clear_rays((RX, RY), [(RX + 4.0, RY)], [True])
    row = cmap.layer[100]
    assert (row[100:161] == 0).all()  # 0 .. 3.0 m, the clipped end included
    assert (row[161:] == NO_INFORMATION).all() and (row[:100] == NO_INFORMATION).all()


def test_inf_beam_clears_to_raytrace_range_without_marking():
    cfg = CostmapConfig(width_cells=200, height_cells=200, track_unknown=True)
    cmap = RollingCostmap(cfg, (RX, RY))
    cmap.mark(np.array([[RX + 2.0, RY]]), (RX, RY))
    cmap.mark(np.array([[RX + 3.2, RY]]), (RX + 3.0, RY))  # seen by another sensor
    assert len(lethal_cells(cmap)) == 2
    # Nav2's inf_is_valid: the beam becomes a point at range_max - 1e-4 (float32)
    ob = cmap.scan_observation([np.inf], 0.0, 0.1, 0.05, 10.0, (RX, RY, 0.0))
    want = float(np.float32(10.0) - np.float32(1e-4))
    assert ob.points_xy[0] == pytest.approx([RX + want, RY], abs=1e-9)
    cmap.update((RX, RY), [ob])
    row = cmap.layer[100]  # robot cell (100, 100); 3.0 m ahead is column 160
    assert (row[100:161] == 0).all()
    assert row[161] == NO_INFORMATION and row[95] == NO_INFORMATION  # no further, not behind
    assert lethal_cells(cmap) == {cell_of(cmap, RX + 3.2, RY)}  # 2 m cleared, 3.2 m kept
    assert cmap.stats["points_marked"] == 2  # the two marks made by hand, none by the beam


def test_nan_and_negative_inf_beams_are_ignored_and_counted():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    ranges = [np.nan, -np.inf, 1.0, 0.01, 20.0]  # beams at 0, 90, 180, 270, 360 degrees
    ob = cmap.scan_observation(ranges, 0.0, math.pi / 2, 0.05, 10.0, (RX, RY, 0.0))
    assert ob.points_xy.shape == (1, 2) and ob.hit.tolist() == [True]
    assert ob.points_xy[0] == pytest.approx([RX - 1.0, RY])
    assert cmap.stats["dropped_nonfinite"] == 2 and cmap.stats["beams_out_of_range"] == 2
    cmap.update((RX, RY), [ob])
    assert lethal_cells(cmap) == {cell_of(cmap, RX - 1.0, RY)}
    # non-finite points handed straight to update are dropped and counted once too
    cmap.update((RX, RY), [Observation((RX, RY), [[np.nan, 0.0]], [True])])
    assert cmap.stats["dropped_nonfinite"] == 3


def test_sensor_pose_yaw_rotates_beams():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    ob = cmap.scan_observation([1.0], 0.0, 0.1, 0.05, 10.0, (RX, RY, math.pi / 2))
    assert ob.points_xy[0] == pytest.approx([RX, RY + 1.0])


def test_marks_persist_until_a_ray_passes_through():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    a = cell_of(cmap, RX + 1.0, RY)
    cmap.update((RX, RY), [Observation((RX, RY), [[RX + 1.0, RY]], [True])])
    assert lethal_cells(cmap) == {a}
    cmap.update((RX, RY), [])
    cmap.update((RX, RY), [Observation((RX, RY), [[RX, RY + 1.5]], [False])])  # a ray in +y
    assert lethal_cells(cmap) == {a}
    # in one update every ray clears before anything marks: another sensor's ray through a
    # fresh mark does not erase it
    b = cell_of(cmap, RX - 1.0, RY)
    cmap.update((RX, RY), [Observation((RX, RY), [[RX - 1.0, RY]], [True]),
                           Observation((RX, RY), [[RX - 2.0, RY]], [False])])
    assert lethal_cells(cmap) == {a, b}
    cmap.update((RX, RY), [Observation((RX, RY), [[RX + 2.0, RY]], [True])])  # through a
    assert lethal_cells(cmap) == {b, cell_of(cmap, RX + 2.0, RY)}


@pytest.mark.parametrize("shared", [True, False])
def test_lidar_clears_depth_marks_only_in_one_shared_layer(shared):
    # a depth point marks a pane; a LiDAR beam then passes through it (the scan sees through
    # glass): one shared layer frees the cell, per-sensor layers (Nav2's obstacle layer for
    # the scan, voxel layer for the camera) keep it until a depth ray passes through
    cmap = RollingCostmap(CostmapConfig(lidar_clears_depth=shared), (RX, RY))
    pane, wall = cell_of(cmap, RX + 1.0, RY), cell_of(cmap, RX, RY + 1.0)
    cmap.update((RX, RY), [Observation((RX, RY), [[RX + 1.0, RY]], [True],
                                       sensor=SENSOR_DEPTH),
                           Observation((RX, RY), [[RX, RY + 1.0]], [True])])
    assert lethal_cells(cmap) == {pane, wall}
    beams = Observation((RX, RY), [[RX + 2.0, RY], [RX, RY + 2.0]], [False, False])
    cmap.update((RX, RY), [beams])
    assert lethal_cells(cmap) == (set() if shared else {pane})   # the scan's own mark goes
    cmap.update((RX, RY), [Observation((RX, RY), [[RX + 2.0, RY]], [False],
                                       sensor=SENSOR_DEPTH)])
    assert lethal_cells(cmap) == set()                           # a depth ray frees it
    # a cell both sensors marked keeps the depth mark when the scan clears its own
    cmap.update((RX, RY), [Observation((RX, RY), [[RX + 1.0, RY]], [True],
                                       sensor=SENSOR_DEPTH),
                           Observation((RX, RY), [[RX + 1.0, RY]], [True])])
    cmap.update((RX, RY), [beams])
    assert lethal_cells(cmap) == (set() if shared else {pane})
    with pytest.raises(ValueError, match="sensor"):
        Observation((RX, RY), [[RX, RY]], [True], sensor=2)


def test_origin_outside_the_window_traces_nothing():
    cmap = RollingCostmap(CostmapConfig(track_unknown=True), (RX, RY))
    cmap.clear_rays((RX + 10.0, RY), [(RX, RY)], [False])
    assert (cmap.layer == NO_INFORMATION).all() and cmap.stats["origins_outside"] == 1


def test_footprint_clearing_frees_marks_under_the_robot():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    pts = np.array([[RX, RY], [RX + 0.15, RY], [RX, RY - 0.15], [RX + 0.3, RY], [RX + 0.5, RY]])
    cmap.mark(pts, (RX, RY))
    assert len(lethal_cells(cmap)) == 5
    cmap.update((RX, RY), [])
    assert lethal_cells(cmap) == {cell_of(cmap, RX + 0.3, RY), cell_of(cmap, RX + 0.5, RY)}


@pytest.mark.parametrize("track_unknown", [False, True])
def test_clear_forgets_every_mark_as_nav2s_clear_entire_costmap(track_unknown):
    cmap = RollingCostmap(CostmapConfig(track_unknown=track_unknown), (RX, RY))
    cmap.update((RX, RY), [Observation((RX, RY), [[RX + 1.0, RY], [RX, RY + 1.2]],
                                       [True, True])])
    assert len(lethal_cells(cmap)) == 2 and cmap.owner.any()
    cmap.clear()
    assert not lethal_cells(cmap) and not cmap.owner.any()
    assert (cmap.classes == NO_CLASS).all()
    assert (cmap.layer == (NO_INFORMATION if track_unknown else FREE_SPACE)).all()


@pytest.mark.parametrize("sensor", [SENSOR_LIDAR, SENSOR_DEPTH])
def test_kept_classes_stay_marked_against_rays_through_them(sensor):
    glass, wall = 4, 1
    cmap = RollingCostmap(CostmapConfig(keep_classes=[glass], lidar_clears_depth=True),
                          (RX, RY))
    a, b = cell_of(cmap, RX + 1.0, RY), cell_of(cmap, RX, RY + 1.0)
    cmap.mark([[RX + 1.0, RY], [RX, RY + 1.0]], (RX, RY), classes=[glass, wall],
              sensor=SENSOR_DEPTH)
    assert lethal_cells(cmap) == {a, b}
    # rays through both marks (depth seeing through the pane, or the scan passing it)
    cmap.clear_rays((RX, RY), [[RX + 2.0, RY], [RX, RY + 2.0]], [True, True], sensor)
    assert lethal_cells(cmap) == {a}
    cmap.clear()
    assert not lethal_cells(cmap)
    with pytest.raises(InputError, match="keep_classes"):
        CostmapConfig(keep_classes=[300])


# --- rolling window ---------------------------------------------------------------------------


def test_window_shift_keeps_marks_at_their_world_position():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    p = (RX + 0.5, RY + 0.25)
    cmap.mark(np.array([p]), (RX, RY))
    r, c = cell_of(cmap, *p)
    ox, oy = cmap.origin_xy
    cmap.update_origin(RX + 0.15, RY)  # 3 cells in +x
    assert cmap.origin_xy == pytest.approx((ox + 0.15, oy))
    assert lethal_cells(cmap) == {(r, c - 3)} and cell_of(cmap, *p) == (r, c - 3)
    assert cmap.stats["window_resets"] == 0
    cmap.update_origin(RX + 100.0, RY)  # far more than the 6 m window
    assert cmap.stats["window_resets"] == 1 and (cmap.layer == 0).all()


def test_window_moves_whole_cells_despite_float_rounding():
    cmap = RollingCostmap(CostmapConfig(), (0.0, 0.0))
    x0 = cmap.origin_cell[0]
    cmap.update_origin(0.15, 0.0)  # 0.15 / 0.05 = 2.9999999999999996 in floating point
    assert cmap.origin_cell[0] - x0 == 3
    assert cell_of(cmap, 0.15, 0.0) == cmap.centre_cell


def test_random_window_shifts_match_world_positions():
    rng = np.random.default_rng(11)
    cfg = CostmapConfig(width_cells=50, height_cells=40)
    cmap = RollingCostmap(cfg, (RX, RY))
    pts = rng.uniform(-0.9, 0.9, (30, 2)) + [RX, RY]
    cmap.mark(pts, (RX, RY))
    alive = np.ones(len(pts), bool)  # a mark that leaves the window is gone for good
    robot = np.array([RX, RY])
    for _ in range(20):
        robot = robot + rng.integers(-6, 7, 2) * 0.05
        cmap.update_origin(*robot)
        rows, cols, inside = cmap.world_to_cell(pts)
        alive &= inside
        assert lethal_cells(cmap) == set(zip(rows[alive].tolist(), cols[alive].tolist(),
                                             strict=True))
        assert cmap.world_to_cell(robot[None])[1][0] == 25  # the robot stays central
    assert cmap.stats["window_resets"] == 0


def test_new_cells_are_unknown_when_tracking_unknown():
    cmap = RollingCostmap(CostmapConfig(track_unknown=True), (RX, RY))
    cmap.layer[:] = 0
    cmap.update_origin(RX + 0.15, RY - 0.1)  # 3 cells +x, 2 cells -y
    assert (cmap.layer[:, -3:] == NO_INFORMATION).all()
    assert (cmap.layer[:2] == NO_INFORMATION).all()
    assert (cmap.layer[2:, :-3] == 0).all()


# --- orientation and the master grid ----------------------------------------------------------


def test_orientation_rows_index_plus_y_columns_plus_x():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    rc, cc = cmap.centre_cell
    assert cell_of(cmap, RX, RY) == (rc, cc) == (60, 60)
    assert cell_of(cmap, RX + 1.0, RY) == (rc, cc + 20)
    assert cell_of(cmap, RX, RY + 1.0) == (rc + 20, cc)
    rows, cols, inside = cmap.world_to_cell(np.array([[RX + 3.1, RY], [np.nan, 0.0]]))
    assert not inside.any()


def test_master_costs_combine_layer_and_inflation_with_unknown_rule():
    cmap = RollingCostmap(CostmapConfig(track_unknown=True), (RX, RY))
    r, c = 30, 30
    cmap.layer[r, c] = LETHAL
    cmap.layer[r, c + 12] = 0  # known free, beyond the inflation radius
    costs = cmap.costs()
    assert costs[r, c] == LETHAL and costs[r, c + 1] == INSCRIBED
    assert costs[r, c + 5] == 152  # unknown cell within inflation takes the inflation cost
    assert costs[r, c + 13] == NO_INFORMATION  # unknown and no inflation: stays unknown
    assert costs[r, c + 12] == 0
    assert np.array_equal(cmap.costs(inflate=False), cmap.layer)


# --- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize("name,value", [
    ("width_cells", 0), ("height_cells", 2.5), ("resolution", 0.0),
    ("obstacle_max_range", -1.0), ("raytrace_max_range", math.inf),
    ("inflation_radius", 0.1), ("cost_scaling_factor", -1.0),
    ("inscribed_radius", math.nan), ("footprint_radius", -0.1), ("track_unknown", "yes"),
])
def test_config_validation_names_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        CostmapConfig(**{name: value})


def test_observation_validation():
    with pytest.raises(ValueError, match="hit"):
        Observation((0.0, 0.0), np.zeros((3, 2)), [True])
    with pytest.raises(ValueError, match="origin_xy"):
        Observation((0.0, 0.0, 0.0), np.zeros((1, 2)), [True])


def test_compact_points_give_the_same_costmap():
    rng = np.random.default_rng(7)
    origin = np.array([0.1, -0.05])
    pts = origin + rng.uniform(-4.0, 4.0, (20000, 2))
    pts[:50] = np.nan
    full, small = RollingCostmap(), RollingCostmap()
    kept = small.compact(origin, pts)
    assert 0 < len(kept) < 0.5 * len(pts)
    full.update((0.0, 0.0), [Observation(origin, pts, np.ones(len(pts), bool))])
    small.update((0.0, 0.0), [Observation(origin, kept, np.ones(len(kept), bool))])
    np.testing.assert_array_equal(full.layer, small.layer)
    assert (full.layer == LETHAL).any()


def _clear_both_ways(cfg, origin, ends, hit, monkeypatch):
    """The same rays through the precomputed table and through per-frame rasterisation."""
    tab, ras = RollingCostmap(cfg, (RX, RY)), RollingCostmap(cfg, (RX, RY))
    tab.clear_rays(origin, ends, hit)
    assert tab._table is not None
    monkeypatch.setattr(costmap_mod, "_RAY_TABLE_MAX_CELLS", 0)
    ras.clear_rays(origin, ends, hit)
    assert ras._table is None
    return tab, ras


def test_ray_table_clears_exactly_the_rasterised_cells(monkeypatch):
    rng = np.random.default_rng(11)
    cfg = CostmapConfig(width_cells=90, height_cells=70, track_unknown=True)
    for trial in range(4):
        origin = np.array([RX, RY]) + rng.uniform(-1.2, 1.2, 2)
        ends = origin + rng.uniform(-4.5, 4.5, (600, 2))   # many clipped, some outside
        ends[:20] = origin + rng.uniform(-0.05, 0.05, (20, 2))   # rays inside one cell
        hit = rng.random(600) < 0.6
        tab, ras = _clear_both_ways(cfg, origin, ends, hit, monkeypatch)
        monkeypatch.undo()
        np.testing.assert_array_equal(tab.layer, ras.layer)
        assert (tab.layer == 0).any() and (tab.layer == NO_INFORMATION).any(), trial
    # and against the loop reference, one ray at a time, its end cell included
    cm = RollingCostmap(CostmapConfig(track_unknown=True), (RX, RY))
    end = (RX - 1.3, RY + 0.45)
    cm.clear_rays((RX, RY), [end], [True])
    line = bresenham(*cm.centre_cell, *cell_of(cm, *end))
    assert {(int(r), int(c)) for r, c in np.argwhere(cm.layer == 0)} == \
        {(int(r), int(c)) for r, c in line}


@pytest.mark.parametrize("obstacle_max_range", [2.5, 3.5])
def test_compact_with_classes_and_long_marking_range(obstacle_max_range):
    rng = np.random.default_rng(5)
    cfg = CostmapConfig(obstacle_max_range=obstacle_max_range, class_radii={1: 0.3, 2: 0.6})
    origin = np.array([0.12, 0.03])
    pts = origin + rng.uniform(-4.0, 4.0, (6000, 2))
    cls = rng.integers(0, 3, 6000).astype(np.uint8)
    full, small = RollingCostmap(cfg), RollingCostmap(cfg)
    kept, kcls = small.compact(origin, pts, cls)
    assert 0 < len(kept) < len(pts)
    full.update((0.0, 0.0), [Observation(origin, pts, np.ones(len(pts), bool), classes=cls)])
    small.update((0.0, 0.0), [Observation(origin, kept, np.ones(len(kept), bool),
                                          classes=kcls)])
    np.testing.assert_array_equal(full.layer, small.layer)
    np.testing.assert_array_equal(full.classes, small.classes)
    np.testing.assert_array_equal(full.costs(), small.costs())
    # marks beyond the ray-trace clip (3 m) exist only with the longer marking range
    r, c = np.nonzero(full.layer == LETHAL)
    far = np.hypot((c + 0.5) * 0.05 + full.origin_xy[0] - origin[0],
                   (r + 0.5) * 0.05 + full.origin_xy[1] - origin[1]) > 3.05
    assert far.any() == (obstacle_max_range > 3.0)


def test_class_aware_inflation_uses_each_class_radius():
    cfg = CostmapConfig(inscribed_radius=0.1, inflation_radius=0.15,
                        class_radii={2: 0.5, 1: 0.15})
    cm = RollingCostmap(cfg)
    origin = np.array([0.0, 0.0])
    person, wall = np.array([[1.0, 0.0]]), np.array([[-1.0, 0.0]])
    cm.update((0.0, 0.0), [Observation(origin, np.vstack([person, wall]), np.ones(2, bool),
                                       classes=np.array([2, 1], np.uint8))])
    costs = cm.costs()
    r, c = cm.centre_cell
    # 0.3 m beyond each obstacle (6 cells): inflated around the person, free around the wall
    assert costs[r, c + 20 + 6] > 0 and costs[r, c - 20 - 6] == 0
    assert cm.classes[r, c + 20] == 2 and cm.classes[r, c - 20] == 1
    assert cm.mean_inflation_radius() == pytest.approx((0.5 + 0.15) / 2)
    # clearing the person cell forgets its class
    cm.update((0.0, 0.0), [Observation(origin, np.array([[1.5, 0.0]]), np.array([False]))])
    assert cm.classes[r, c + 20] == 255


def test_corridor_width_inflation_follows_the_measured_width():
    cfg = CostmapConfig(corridor_inflation=True, corridor_fraction=0.3, inscribed_radius=0.1)
    cm = RollingCostmap(cfg)
    ys = np.linspace(-2.0, 2.0, 81)
    walls = np.vstack([np.stack([ys, np.full_like(ys, 0.6)], 1),
                       np.stack([ys, np.full_like(ys, -0.6)], 1)])
    cm.update((0.0, 0.0), [Observation((0.0, 0.0), walls, np.ones(len(walls), bool))],
              robot_yaw=0.0)
    # walls at +-0.6 m: the first lethal cells start 0.575-0.6 m away on either side
    assert cm.corridor_width == pytest.approx(1.2, abs=0.06)
    assert cm.inflation_radius() == pytest.approx(0.3 * cm.corridor_width / 2)
    # one side open: the last width holds
    cm.update((0.0, 0.0), [Observation((0.0, 0.0), walls[:81], np.ones(81, bool))],
              robot_yaw=0.0)
    assert cm.corridor_width == pytest.approx(1.2, abs=0.06)
    with pytest.raises(ValueError, match="class_radii"):
        CostmapConfig(class_radii={300: 0.2})


# --- Nav2's rules, against the transcription of its obstacle layer ---------------------------


def _nav2_layer(cfg, cmap):
    from nav2_obstacle_layer import ObstacleLayer

    src = {"observation_sources": "s",
           "s": {"marking": True, "clearing": True, "raytrace_max_range": cfg.raytrace_max_range,
                 "obstacle_max_range": cfg.obstacle_max_range}}
    layer = ObstacleLayer(cfg.width_cells, cfg.height_cells, cfg.resolution, src,
                          cfg.footprint_radius, track_unknown=True)
    layer.place(cmap.origin_cell)
    return layer


def test_rays_clear_what_nav2s_raytrace_freespace_clears():
    rng = np.random.default_rng(3)
    cfg = CostmapConfig(width_cells=90, height_cells=70, track_unknown=True)
    for trial in range(6):
        cmap = RollingCostmap(cfg, (RX, RY))
        nav2 = _nav2_layer(cfg, cmap)
        origin = np.array([RX, RY]) + rng.uniform(-1.5, 1.5, 2)
        ends = origin + rng.uniform(-5.0, 5.0, (300, 2))   # clipped, leaving the window
        cmap.clear_rays(origin, ends, np.ones(len(ends), bool))
        nav2.raytrace_freespace(nav2.sources["s"], origin, np.c_[ends, np.zeros(len(ends))])
        np.testing.assert_array_equal(cmap.layer, nav2.layer(), err_msg=str(trial))


@pytest.mark.parametrize("yaw", [0.0, 0.3, 1.0, 2.5])
def test_footprint_is_nav2s_filled_polygon(yaw):
    cfg = CostmapConfig(track_unknown=True, footprint_radius=0.22)
    for dx in (0.0, 0.013, 0.031):
        cmap = RollingCostmap(cfg, (RX + dx, RY - dx))
        nav2 = _nav2_layer(cfg, cmap)
        cmap.robot_yaw = yaw
        cmap.clear_footprint()
        nav2.clear_footprint((RX + dx, RY - dx, yaw))
        np.testing.assert_array_equal(cmap.layer, nav2.layer())
        assert 40 < (cmap.layer == FREE_SPACE).sum() < 80


def test_a_depth_ray_leaves_the_lidars_mark_in_separate_layers():
    for shared in (False, True):
        cmap = RollingCostmap(CostmapConfig(lidar_clears_depth=shared), (RX, RY))
        wall = cell_of(cmap, RX + 1.0, RY)
        cmap.update((RX, RY), [Observation((RX, RY), [[RX + 1.0, RY]], [True])])
        cmap.update((RX, RY), [Observation((RX, RY), [[RX + 2.0, RY]], [False], mark=False,
                                           sensor=SENSOR_DEPTH)])
        assert lethal_cells(cmap) == (set() if shared else {wall})


def test_a_kept_mark_stays_under_a_mark_of_another_class_and_any_ray():
    glass, wall = 4, 1
    cmap = RollingCostmap(CostmapConfig(keep_classes=[glass]), (RX, RY))
    a = cell_of(cmap, RX + 1.0, RY)
    cmap.mark([[RX + 1.0, RY]], (RX, RY), classes=[glass], sensor=SENSOR_DEPTH)
    cmap.mark([[RX + 1.0, RY]], (RX, RY), classes=[wall], sensor=SENSOR_DEPTH)
    for sensor in (SENSOR_DEPTH, SENSOR_LIDAR):
        cmap.clear_rays((RX, RY), [[RX + 2.0, RY]], [True], sensor)
    assert lethal_cells(cmap) == {a}


def test_a_beam_at_range_max_is_out_of_range_as_laser_geometry_has_it():
    cmap = RollingCostmap(CostmapConfig(), (RX, RY))
    ob = cmap.scan_observation([10.0, 9.5, 0.05], 0.0, 0.5, 0.05, 10.0, (RX, RY, 0.0))
    assert len(ob.points_xy) == 2 and cmap.stats["beams_out_of_range"] == 1
