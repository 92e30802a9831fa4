"""Truth metrics of the replay harness (distill/eval/truth.py) on tiny constructed grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from distill.core.classes import CLASSES, FLOOR, WALL
from distill.data.occupancy_map import FREE, OCCUPIED, OccupancyMap
from distill.eval.truth import (
    CAUSES,
    CLASS_KEYS,
    PERSISTED_ORIGINS,
    SOURCES,
    FrameScorer,
    FrameTruth,
    MarkRecord,
    Marks,
    SceneTruth,
    Sensor,
    camera_sensor,
    coverage,
    decompose,
    depth_edges,
    frame_truth,
    jitter_split,
    marks,
    observable,
    score,
)
from distill.runtime.costmap import LETHAL, CostmapConfig, RollingCostmap
from distill.runtime.fuse import SOURCE_LEARNED, SOURCE_TOF
from distill.runtime.pipeline import (
    FusionPipeline,
    LidarSpec,
    PipelineConfig,
    RuntimeFrame,
    StepResult,
    named_config,
)

RES = 0.05
N = 80                                   # a 4 x 4 m window, cell (0, 0) at the world origin
# optical frame (x right, y down, z forward) in the base frame (x forward, y left, z up)
R_OPT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _truth(occ: np.ndarray, glass: np.ndarray | None = None,
           lidar_plane: np.ndarray | None = None) -> FrameTruth:
    """A FrameTruth on the window from constructed masks (glass: band cells that are glass)."""
    glass = np.zeros_like(occ) if glass is None else glass
    st = SceneTruth(_map(occ | glass), _map(occ), _map(occ if lidar_plane is None
                                                       else lidar_plane), 0.2)
    return frame_truth(st, None, (0, 0), occ.shape, RES)


def _map(occ: np.ndarray) -> OccupancyMap:
    return OccupancyMap(np.where(occ, OCCUPIED, FREE).astype(np.int8), RES, (0.0, 0.0, 0.0))


def _cell(x: float, y: float) -> tuple[int, int]:
    return int(math.floor(y / RES)), int(math.floor(x / RES))


def _frame(pose=(1.0, 1.0, 0.0), w=64, h=8, fx=100.0, **kw) -> RuntimeFrame:
    K = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R_OPT
    T[2, 3] = 0.3
    return RuntimeFrame(0.0, pose, K, T, **kw)


def test_a_wall_hides_what_is_behind_it_and_glass_does_not_hide_from_the_camera():
    occ = np.zeros((N, N), bool)
    occ[20:60, _cell(2.0, 0)[1]] = True          # a wall at x = 2.0 m
    behind = _cell(2.5, 2.0)
    occ[behind] = True                           # an obstacle behind it
    lidar = Sensor("lidar", (1.0, 2.0), 0.0, 2 * math.pi)
    seen = observable(_truth(occ), lidar, None, 2.5, 2.5)
    assert seen[_cell(2.0, 2.0)] and not seen[behind]
    # every face cell of a wall 2.4 m away is hit where it is in range (rays a quarter
    # cell apart at 2.5 m)
    wall = np.zeros((N, N), bool)
    wall[:, _cell(3.4, 0)[1]] = True
    seen = observable(_truth(wall), lidar, None, 2.5, 2.5)
    face = [r for r in range(N) if math.hypot(2.4, abs((r + 0.5) * RES - 2.0) + RES) < 2.5]
    assert len(face) > 20 and all(seen[r, _cell(3.4, 0)[1]] for r in face)
    assert not seen[:, _cell(3.4, 0)[1] + 1:].any()
    # the same wall made of glass: the camera sees it and through it, the LiDAR only
    # through it
    g = np.zeros_like(occ)
    g[20:60, _cell(2.0, 0)[1]] = True
    ft = _truth(occ & ~g, glass=g)
    camera = Sensor("camera", (1.0, 2.0), -0.6, 1.2)
    cam = observable(ft, None, camera, 2.5, 2.5)
    assert cam[_cell(2.0, 2.0)] and cam[behind]
    lid = observable(ft, lidar, None, 2.5, 2.5)
    assert not lid[_cell(2.0, 2.0)] and lid[behind]
    assert ft.truth[_cell(2.0, 2.0)]             # glass is still a true obstacle


def test_out_of_view_beyond_range_and_off_the_scan_plane_are_not_observable():
    occ = np.zeros((N, N), bool)
    near, far, back = _cell(3.3, 2.0), _cell(3.7, 2.0), _cell(0.5, 2.0)
    low = _cell(2.0, 3.0)                        # a table top: in the band, not at 0.2 m
    for c in (near, far, back, low):
        occ[c] = True
    plane = occ.copy()
    plane[low] = False
    ft = _truth(occ, lidar_plane=plane)
    frame = _frame(pose=(1.0, 2.0, 0.0))
    camera = camera_sensor(frame, (8, 64))
    assert camera.span == pytest.approx(math.atan(32 / 100) + math.atan(31 / 100))
    cam = observable(ft, None, camera, 2.5, 2.5)
    assert cam[near] and not cam[far] and not cam[back] and not cam[low]
    lidar = Sensor("lidar", (1.0, 2.0), 0.0, 2 * math.pi)
    lid = observable(ft, lidar, None, 2.5, 2.5)
    assert lid[back] and lid[near] and not lid[far] and not lid[low]


def test_precision_within_one_cell_forgives_a_wall_one_cell_off():
    occ = np.zeros((N, N), bool)
    occ[20:60, 40] = True
    ft = _truth(occ)
    lethal = np.zeros_like(occ)
    lethal[20:60, 39] = True                     # every hit one cell in front of the face
    s = score(lethal, ft, ft.truth)
    assert s["precision"] == 0.0 and s["precision_1cell"] == 1.0
    assert s["false_cells"] == 40 and s["recall"] == 0.0
    lethal[30, 20] = True                        # and one cell far from anything
    assert score(lethal, ft, None)["precision_1cell"] == pytest.approx(40 / 41)


def test_depth_edges_find_discontinuities_not_planes():
    v, u = np.mgrid[0:40, 0:60].astype(np.float64)
    floor = (1.0 / (0.002 * (v + 5) + 0.0005 * u)).astype(np.float32)   # a tilted plane
    assert not depth_edges(floor).any()
    step = np.full((40, 60), 2.0, np.float32)
    step[:, 30:] = 3.0
    e = depth_edges(step)
    assert e[:, 27:33].all() and not e[:, :25].any() and not e[:, 35:].any()


def _scene_result(frame: RuntimeFrame):
    """A costmap window and a StepResult built by hand: truth is a wall at x = 1.75 m."""
    cm = RollingCostmap(CostmapConfig(width_cells=40, height_cells=40), frame.pose[:2])
    assert cm.origin_cell == (0, 0)
    occ = np.zeros((40, 40), bool)
    occ[:, 35] = True
    ft = frame_truth(SceneTruth(_map(occ)), None, (0, 0), (40, 40), RES)
    # base-frame points: learned floor (hallucinated), learned beyond range (true surface
    # at 4 m), ToF on the wall (true), ToF next to it (misplaced)
    cloud = np.array([[0.21, 0.41, 0.06], [0.56, -0.39, 0.3], [0.76, 0.01, 0.3],
                      [0.62, 0.21, 0.3]], np.float32)
    src = np.array([SOURCE_LEARNED, SOURCE_LEARNED, SOURCE_TOF, SOURCE_TOF], np.uint8)
    pix = np.array([0, 1, 2, 3])                 # pixels (0, 0), (0, 1), (0, 2), (0, 3)
    layer = np.zeros((40, 40), np.uint8)
    world = cloud[:, :2] + np.array(frame.pose[:2], np.float32)
    rows, cols, _ = cm.world_to_cell(world)
    layer[rows, cols] = LETHAL
    lidar_art = _cell(1.0 + 0.12 + 0.5, 1.0)     # a LiDAR return in free space
    layer[lidar_art] = LETHAL
    persisted = _cell(1.22, 1.52)                # marked frames ago, never cleared
    layer[persisted] = LETHAL
    res = StepResult(0.0, None, None, None, cloud, src, layer, (0.0, 0.0), {}, 0.0, {},
                     pix, 1)
    return cm, ft, res, {"lidar": lidar_art, "persisted": persisted,
                         "floor": (rows[0], cols[0]), "beyond": (rows[1], cols[1]),
                         "true": (rows[2], cols[2]), "misplaced": (rows[3], cols[3])}


def test_the_false_cells_add_up_and_each_has_its_source_class_and_cause():
    n = 8
    scan = np.full(n, np.inf, np.float32)
    scan[0] = 0.5                                # beam 0 along +x from the LiDAR at 0.12 m
    spec = LidarSpec(0.0, 2 * math.pi / n, 0.05, 10.0, np.eye(4))
    spec.T_base_lidar[0, 3] = 0.12
    labels = np.full((4, 8), WALL, np.uint8)
    labels[0, 0] = FLOOR
    gt = np.full((4, 8), 0.7, np.float32)
    gt[0, 1] = 4.0                               # the true surface is 4 m away
    K = np.array([[100.0, 0, 1.0], [0, 100.0, 0.0], [0, 0, 1]])   # pixel (0, 1): on axis
    T = np.eye(4)
    T[:3, :3] = R_OPT
    frame = RuntimeFrame(0.0, (1.0, 1.0, 0.0), K, T, tof=np.zeros((4, 8), np.float32),
                         scan=scan, lidar=spec, labels=labels)
    cm, ft, res, where = _scene_result(frame)
    mk = marks(res, frame, cm, 2.5, True, gt, np.zeros((4, 8), bool))
    assert mk.lidar[where["lidar"]] and mk.lidar.sum() == 1
    fc = decompose(res.costmap == LETHAL, ft, mk)
    counts = fc.counts()
    n_false = int(((res.costmap == LETHAL) & ~ft.truth).sum())
    assert n_false == 5
    for group in ("false_by_source", "false_by_class", "false_by_cause"):
        assert sum(counts[group].values()) == n_false, group
    got = {(int(r), int(c)): (SOURCES[s], CLASS_KEYS[k], CAUSES[u])
           for r, c, s, k, u in zip(fc.rows, fc.cols, fc.source, fc.cls, fc.cause,
                                    strict=True)}
    assert got[where["floor"]] == ("learned", "floor", "hallucinated")
    assert got[where["beyond"]] == ("learned", "wall", "beyond_range")
    assert got[where["misplaced"]] == ("tof", "wall", "misplaced")
    assert got[where["lidar"]] == ("lidar", "lidar", "lidar")
    assert got[where["persisted"]] == ("persisted", "persisted", "persisted")
    assert where["true"] not in got
    # a point that may not mark yet (the persistence safeguard) leaves its cell persisted
    res.pending_cells = np.zeros(res.costmap.shape, bool)
    res.pending_cells[where["floor"]] = True
    fc = decompose(res.costmap == LETHAL, ft, marks(res, frame, cm, 2.5, True, gt))
    i = [(int(r), int(c)) for r, c in zip(fc.rows, fc.cols, strict=True)].index(where["floor"])
    assert SOURCES[fc.source[i]] == "persisted"
    res.pending_cells = None
    # without labels or true depth: the same sources, classes unlabelled, no depth causes
    frame.labels = None
    counts = decompose(res.costmap == LETHAL, ft, marks(res, frame, cm, 2.5, True)).counts()
    assert counts["false_by_class"]["unlabelled"] == 3
    assert counts["false_by_cause"]["beyond_range"] == 0
    assert set(CLASS_KEYS[:len(CLASSES)]) == set(CLASSES)


def test_cloud_pixel_names_each_points_pixel_on_the_working_grid():
    h, w, fx = 24, 32, 420.0                     # auto stride 4 at 5 cm cells
    tof = np.zeros((h, w), np.float32)
    tof[8:, :] = np.linspace(0.8, 1.6, w)[None]
    frame = _frame(pose=(0.0, 0.0, 0.0), w=w, h=h, fx=fx, tof=tof,
                   conf=np.ones((h, w), np.float32))
    res = FusionPipeline(named_config("S")).step(frame)
    k = res.grid_stride
    assert k == 4 and res.cloud_pixel is not None and len(res.cloud_pixel) == len(res.cloud)
    v, u = np.divmod(res.cloud_pixel, -(-w // k))
    v, u = v * k, u * k
    z = tof[v, u]
    K = np.asarray(frame.K)
    opt = np.stack([(u - K[0, 2]) / fx * z, (v - K[1, 2]) / fx * z, z], 1)
    np.testing.assert_allclose(opt @ R_OPT.T + frame.T_base_camera[:3, 3], res.cloud,
                               atol=1e-5)
    assert FusionPipeline(named_config("L")).step(frame).cloud_pixel is None


def test_jitter_splits_into_the_robots_motion_and_flicker():
    shape, oc = (N, N), (0, 0)
    win = (oc, shape)
    before = Sensor("camera", (2.0, 2.0), -0.5, 1.0)          # looking along +x
    after = Sensor("camera", (2.0, 2.0), math.pi / 2 - 0.5, 1.0)   # turned to +y in place
    cb, ca = (coverage(s, oc, shape, RES, 3.0) for s in (before, after))
    ahead, left = _cell(3.0, 2.0), _cell(2.0, 3.0)
    # a pure rotation: the cell ahead left the view, the one on the left entered it
    split = jitter_split({left}, {ahead}, win, win, ca, cb)
    assert split == {"motion": 2, "flicker": 0, "other": 0}
    # standing still: a cell in view that toggles is flicker
    split = jitter_split({ahead, _cell(3.5, 2.1)}, {ahead}, win, win, cb, cb)
    assert split == {"motion": 0, "flicker": 1, "other": 0}
    # a cell that left the window with a shift of the window is motion
    shifted = ((10, 0), shape)
    edge = (40, 5)                               # global (row, col): left of the new window
    split = jitter_split(set(), {edge}, shifted, win, cb, cb)
    assert split["motion"] == 1 and split["flicker"] == 0


def test_seen_recall_has_one_denominator_and_credits_what_only_the_camera_sees():
    """Glass across the view at x = 2.8 m, a wall behind it at 3.5 m: the LiDAR sees only
    the wall, the camera the glass too. L marks all it could see (observable recall 1, as
    L+D), but the glass is part of what the robot sees, so L's seen recall is lower."""
    pose = (2.0, 2.0, 0.0)
    wall, glass = np.zeros((N, N), bool), np.zeros((N, N), bool)
    wall[15:65, _cell(3.5, 0)[1]] = True
    glass[30:50, _cell(2.8, 0)[1]] = True
    st = SceneTruth(_map(wall | glass), _map(wall), _map(wall), 0.2)
    n = 360
    spec = LidarSpec(-math.pi, 2 * math.pi / n, 0.05, 10.0, np.eye(4))
    frame = _frame(pose=pose, tof=np.zeros((8, 64), np.float32),
                   scan=np.full(n, np.inf, np.float32), lidar=spec)
    base = PipelineConfig(costmap=CostmapConfig(width_cells=N, height_cells=N))
    from distill.eval.replay import LabelBackend

    pipes = {c: FusionPipeline(named_config(c, base), LabelBackend("metric_depth"))
             for c in ("L", "L+D")}
    for p in pipes.values():
        p.costmap = RollingCostmap(p.cfg.costmap, pose[:2])
        assert p.costmap.origin_cell == (0, 0)
    scorer = FrameScorer(frame, st)
    ft = scorer.truth(pipes["L"])
    by_lidar = scorer.observable(pipes["L"])
    seen = scorer.seen(pipes["L"])
    assert (seen == scorer.seen(pipes["L+D"])).all()          # one denominator
    in_view = seen & glass
    assert in_view.any() and not (by_lidar & glass).any()     # glass: the camera only
    lethal = {"L": by_lidar, "L+D": by_lidar | in_view}
    m = {}
    for c, p in pipes.items():
        layer = np.where(lethal[c], LETHAL, 0).astype(np.uint8)
        res = StepResult(0.0, None, None, None, np.zeros((0, 3), np.float32), None, layer,
                         (0.0, 0.0), {}, 0.0, {})
        m[c] = scorer.metrics(res, p)
    assert ft.truth[lethal["L+D"]].all()
    assert m["L"]["recall_observable"] == m["L+D"]["recall_observable"] == 1.0
    assert m["L"]["seen_cells"] == m["L+D"]["seen_cells"] == seen.sum()
    assert m["L+D"]["recall_seen"] == 1.0
    assert m["L"]["recall_seen"] == pytest.approx(by_lidar.sum() / seen.sum())
    assert m["L"]["recall_seen"] < m["L+D"]["recall_seen"]


def test_a_persisted_false_cell_keeps_the_attribution_of_its_last_marking():
    n = 8
    scan = np.full(n, np.inf, np.float32)
    scan[0] = 0.5
    spec = LidarSpec(0.0, 2 * math.pi / n, 0.05, 10.0, np.eye(4))
    spec.T_base_lidar[0, 3] = 0.12
    labels = np.full((4, 8), WALL, np.uint8)
    labels[0, 0] = FLOOR
    gt = np.full((4, 8), 0.7, np.float32)
    gt[0, 1] = 4.0
    K = np.array([[100.0, 0, 1.0], [0, 100.0, 0.0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R_OPT
    frame = RuntimeFrame(0.0, (1.0, 1.0, 0.0), K, T, tof=np.zeros((4, 8), np.float32),
                         scan=scan, lidar=spec, labels=labels)
    cm, ft, res, where = _scene_result(frame)
    lethal = res.costmap == LETHAL
    record = MarkRecord()
    first = decompose(lethal, ft, marks(res, frame, cm, 2.5, True, gt, np.zeros((4, 8), bool)),
                      record=record)
    assert first.counts()["persisted_by_source"]["unrecorded"] == 1   # marked before it began
    # the next frame marks nothing and the wall cell the ToF hit is gone (a moving object):
    # every lethal cell persists
    occ = np.zeros((40, 40), bool)
    occ[:, 35] = True
    occ[where["true"]] = False
    ft2 = frame_truth(SceneTruth(_map(occ)), None, (0, 0), (40, 40), RES)
    e = np.zeros(0, np.int64)
    none = Marks(np.zeros((40, 40), bool), e, e, e.astype(np.uint8), e, e)
    fc = decompose(lethal, ft2, none, record=record)
    got = {(int(r), int(c)): (SOURCES[s], CLASS_KEYS[k], CAUSES[u], PERSISTED_ORIGINS[o])
           for r, c, s, k, u, o in zip(fc.rows, fc.cols, fc.source, fc.cls, fc.cause,
                                       fc.origin, strict=True)}
    assert {v[0] for v in got.values()} == {"persisted"}
    assert got[where["floor"]][1:] == ("floor", "hallucinated", "learned")
    assert got[where["beyond"]][1:] == ("wall", "beyond_range", "learned")
    assert got[where["misplaced"]][1:] == ("wall", "misplaced", "tof")
    assert got[where["lidar"]][1:] == ("lidar", "lidar", "lidar")
    assert got[where["true"]][1:] == ("wall", "moved", "tof")
    assert got[where["persisted"]][1:] == ("persisted", "persisted", "unrecorded")
    counts = fc.counts()
    n_false = int((lethal & ~ft2.truth).sum())
    assert n_false == 6
    for group in ("false_by_source", "false_by_class", "false_by_cause"):
        assert sum(counts[group].values()) == n_false, group
    assert sum(counts["persisted_by_source"].values()) == counts["false_by_source"]["persisted"]
    # the window moves 3 cells along +x and 2 along +y: the record moves with it
    ft3 = frame_truth(SceneTruth(_map(occ)), None, (3, 2), (40, 40), RES)
    shifted = np.zeros_like(lethal)
    shifted[:-2, :-3] = lethal[2:, 3:]
    fc = decompose(shifted, ft3, none, record=record)
    r, c = where["floor"]
    i = [(int(a), int(b)) for a, b in zip(fc.rows, fc.cols, strict=True)].index((r - 2, c - 3))
    assert (CLASS_KEYS[fc.cls[i]], PERSISTED_ORIGINS[fc.origin[i]]) == ("floor", "learned")
    # without a record persisted cells keep the old names
    plain = decompose(lethal, ft2, none).counts()
    assert plain["false_by_class"]["persisted"] == plain["false_by_cause"]["persisted"] == 6


def test_person_scores_count_the_cells_labelled_person():
    """A lethal cell labelled person at a true person is a hit, one elsewhere is not; the
    lethal cells at a true person that are not labelled person are missed."""
    from distill.eval.truth import person_scores

    lethal = np.zeros((5, 5), bool)
    lethal[1, 1] = lethal[1, 2] = lethal[4, 4] = True
    near = np.zeros((5, 5), bool)
    near[0:3, 0:3] = True
    labelled = np.zeros((5, 5), bool)
    labelled[1, 1] = labelled[4, 4] = True
    s = person_scores(lethal, labelled, near)
    assert s["person_precision"] == 0.5 and s["person_recall"] == 0.5
    assert s["person_cells"] == 2
    assert np.isnan(person_scores(lethal, np.zeros((5, 5), bool), near)["person_precision"])


def test_the_frame_truth_knows_where_its_people_are():
    from distill.eval.truth import SceneTruth, frame_truth

    empty = OccupancyMap(np.full((40, 40), FREE, np.int8), 0.05, (0.0, 0.0, 0.0))
    # object, class, cx, cy, r, z0, z1: a person and a (moving) chair
    moving = np.array([[0, 2, 0.5, 0.5, 0.1, 0.0, 1.7], [1, 3, 1.5, 1.5, 0.1, 0.0, 0.8]])
    ft = frame_truth(SceneTruth(empty), moving, (0, 0), (40, 40), 0.05)
    assert ft.person_near1[10, 10] and not ft.person_near1[30, 30]
    assert ft.truth[30, 30]   # the chair is an obstacle, not a person
    assert frame_truth(SceneTruth(empty), None, (0, 0), (40, 40), 0.05).person_near1 is None
