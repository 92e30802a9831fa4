"""Contact sheet (distill data show) and the shared colour maps."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from distill.config import compose
from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.data import colorize as cz
from distill.data import show
from distill.data.framestore import (
    Camera,
    FrameRef,
    FrameStore,
    FrameStoreError,
    FrameStoreWriter,
    Lidar,
    StoreMeta,
)

H, W = 24, 32
MAGENTA = np.array(cz.INVALID_COLOR, np.uint8)


def _lidar() -> Lidar:
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.0, 0.2)
    inc = 2 * math.pi / 36
    return Lidar(T, -math.pi, math.pi - inc, inc, 0.05, 8.0)


def _make_store(root, modalities=("rgb", "tof", "conf", "gt", "teacher", "seg", "scan"),
                lidar=True, n=2, seqs=("corridor",)):
    T_base_camera = np.eye(4)   # optical frame (z forward, x right, y down) on the robot
    T_base_camera[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T_base_camera[:3, 3] = (0.2, 0.0, 0.5)
    meta = StoreMeta(name="tiny", camera=Camera(W, H, 30.0, 30.0, W / 2, H / 2),
                     T_base_camera=T_base_camera,
                     lidar=_lidar() if lidar else None, modalities=tuple(modalities),
                     teacher_kind="relative_depth" if "teacher" in modalities else None,
                     sequences=list(seqs))
    rng = np.random.default_rng(0)
    gt = np.broadcast_to(np.linspace(1.0, 4.0, W, dtype=np.float32), (H, W)).copy()
    with FrameStoreWriter(root, meta) as w:
        for seq, i in ((s, i) for s in seqs for i in range(n)):
            tof = gt.copy()
            tof[:, :8] = 0.0                         # invalid band on the left (25 %)
            conf = np.where(tof > 0, 0.9, 0.1).astype(np.float32)
            seg = np.zeros((H, W), np.uint8)
            seg[:12] = 1
            seg[:, 28:] = IGNORE_INDEX
            scan = np.full(36, 3.0, np.float32)
            scan[:4] = np.inf                         # a few no-return beams
            scan[10] = np.nan
            arrays = dict(rgb=rng.integers(0, 255, (H, W, 3), dtype=np.uint8), tof=tof,
                          conf=conf, gt=gt, teacher=gt / 2.5, seg=seg, scan=scan)
            w.write(seq, i, 1_000_000 * i, pose=(0.5 * i, 0.0, 0.1),
                    **{m: arrays[m] for m in modalities})
    return root


# --------------------------------------------------------------------------- colour maps


def test_depth_invalid_pixels_get_exact_marker_and_valid_never_do():
    d = np.array([[0.0, np.nan, np.inf, -1.0], [0.01, 1.0, 6.0, 60.0]], np.float32)
    rgb = cz.colorize_depth(d, max_depth=6.0)
    assert rgb.shape == (2, 4, 3) and rgb.dtype == np.uint8
    assert (rgb[0] == MAGENTA).all()
    assert not (rgb[1] == MAGENTA).all(axis=-1).any()
    # fixed metric scale: 3 m of 0..6 m is the middle of the map, >= 6 m the top
    assert (cz.colorize_depth(np.full((1, 1), 3.0), 6.0)[0, 0] == cz.TURBO_LUT[128]).all()
    assert (rgb[1, 2] == cz.TURBO_LUT[255]).all() and (rgb[1, 3] == cz.TURBO_LUT[255]).all()
    assert not (cz.TURBO_LUT == MAGENTA).all(axis=1).any()
    with pytest.raises(ValueError, match="max_depth"):
        cz.colorize_depth(d, max_depth=0.0)
    # a sensor's valid range: at or beyond max_valid is invalid too (ToF: eq. 2's 5 m,
    # exclusive)
    tof = cz.colorize_depth(np.array([[0.01, 4.999, 5.0, 60.0]], np.float32), 6.0,
                            max_valid=5.0)
    assert (tof[0] == MAGENTA).all(axis=-1).tolist() == [False, False, True, True]
    assert not hasattr(cz, "invalid_fraction")   # one definition: distill.data.depth


def test_tof_panel_reports_the_papers_invalid_fraction(tmp_path):
    """ToF 0 in 8 of 32 columns and 5.5 m in 4 more: 12 / 32 = 37.5 % invalid (0 or > 5 m),
    all drawn magenta; with hybrid d_max = 6 m only the 8 zero columns are (25 %)."""
    from distill.data.hybrid import HybridConfig

    store = FrameStore(_make_store(tmp_path / "s", ("rgb", "tof", "gt"), lidar=False, n=1))
    fr = store.read(FrameRef("corridor", 0))
    fr.tof[:, 8:12] = 5.5
    cols = show.sheet_columns(store.meta)
    tof = show._frame_panels(fr, store.meta, cols, 6.0, HybridConfig())["tof"]
    assert tof.title == "ToF depth\n37.5% invalid (0 or > 5 m)"
    magenta = (tof.image == MAGENTA).all(axis=-1)
    assert magenta[:, :12].all() and not magenta[:, 12:].any()
    wide = show._frame_panels(fr, store.meta, cols, 6.0, HybridConfig(d_max=6.0))["tof"]
    assert wide.title == "ToF depth\n25.0% invalid (0 or > 6 m)"
    assert (wide.image == MAGENTA).all(axis=-1).sum() == 8 * H
    gt = show._frame_panels(fr, store.meta, cols, 6.0, HybridConfig())["gt"]
    assert gt.title == "ground truth\n0.0% no truth"


def test_class_palette_and_source_palette():
    seg = np.array([[0, 2, 4], [5, IGNORE_INDEX, 1]], np.uint8)
    rgb = cz.colorize_labels(seg)
    assert (rgb[0, 1] == cz.CLASS_PALETTE[CLASSES.index("person")]).all()
    assert (rgb[0, 2] == cz.CLASS_PALETTE[CLASSES.index("glass")]).all()
    assert tuple(rgb[1, 1]) == cz.IGNORE_COLOR
    assert len({tuple(c) for c in cz.CLASS_PALETTE} | {cz.IGNORE_COLOR}) == len(CLASSES) + 1
    with pytest.raises(ValueError, match=r"\[7\]"):
        cz.colorize_labels(np.array([[7]], np.uint8))

    from distill.data import hybrid

    src = np.array([[hybrid.SOURCE_NONE, hybrid.SOURCE_TOF, hybrid.SOURCE_TEACHER]], np.uint8)
    out = cz.colorize_source(src)
    for j, name in enumerate(("none", "ToF", "teacher")):
        assert cz.SOURCE_NAMES[src[0, j]] == name
        assert (out[0, j] == cz.SOURCE_PALETTE[src[0, j]]).all()
    with pytest.raises(ValueError, match="source codes"):
        cz.colorize_source(np.array([[3]]))


def test_normalize_per_frame_uses_percentiles_and_keeps_nan():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, np.nan], np.float32)
    norm, lo, hi = cz.normalize_per_frame(x, 0.0, 100.0)
    assert (lo, hi) == (0.0, 4.0)
    np.testing.assert_allclose(norm[:5], [0, 0.25, 0.5, 0.75, 1.0])
    assert np.isnan(norm[5])
    assert (cz.colorize_unitless(norm)[5] == MAGENTA).all()


# --------------------------------------------------------------------------- frames, scan


def test_select_frames_specs_and_clear_errors(tmp_path):
    store = FrameStore(_make_store(tmp_path / "s", n=5))
    assert show.select_frames(store, None, count=3) == [FrameRef("corridor", i) for i in (0, 2, 4)]
    assert show.select_frames(store, None, count=9) == store.frames()
    assert show.select_frames(store, "corridor/000003") == [FrameRef("corridor", 3)]
    assert show.select_frames(store, 1) == [FrameRef("corridor", 1)]
    assert show.select_frames(store, ["corridor/4", "0"]) == [FrameRef("corridor", 4),
                                                             FrameRef("corridor", 0)]
    for bad in ("corridor/99", "lobby/0", "7", "corridor/x"):
        with pytest.raises(FrameStoreError, match=r"corridor: 0\.\.4 \(5 frames\)"):
            show.select_frames(store, bad)
    two = FrameStore(_make_store(tmp_path / "two", n=1, seqs=("a", "b")))
    with pytest.raises(FrameStoreError, match=r"ambiguous.*\['a', 'b'\]"):
        show.select_frames(two, 0)
    assert show.select_frames(two, "b/0") == [FrameRef("b", 0)]


def test_scan_points_in_base_frame():
    lidar = _lidar()
    scan = np.full(36, np.nan, np.float32)
    scan[18] = 2.0          # angle 0: straight ahead
    scan[27] = np.inf       # angle +90 deg: left, no return
    scan[0] = 20.0          # beyond range_max: invalid
    hits, ends, bad = show.scan_points(scan, lidar)
    np.testing.assert_allclose(hits, [[2.1, 0.0]], atol=1e-6)
    np.testing.assert_allclose(ends, [[0.1, 8.0]], atol=1e-6)
    assert bad == 34


def test_fov_rays_pass_through_the_image_edges():
    """Pixel centres are integers, so the edges are u = -0.5 and u = W - 0.5: a principal
    point at the image centre ((W - 1) / 2) gives a symmetric field of view."""
    centred = show.fov_rays(Camera(W, H, 30.0, 30.0, (W - 1) / 2, H / 2))
    np.testing.assert_allclose(centred, [[-16 / 30, 0, 1], [16 / 30, 0, 1]])
    off = show.fov_rays(Camera(W, H, 30.0, 30.0, W / 2, H / 2))
    np.testing.assert_allclose(off[:, 0], [-16.5 / 30, 15.5 / 30])


def test_columns_follow_the_modalities(tmp_path):
    full = FrameStore(_make_store(tmp_path / "full"))
    assert show.sheet_columns(full.meta) == ["rgb", "tof", "conf", "gt", "teacher_raw",
                                             "teacher_metric", "source", "seg", "lidar"]
    bare = FrameStore(_make_store(tmp_path / "bare", ("rgb", "tof", "scan"), lidar=False))
    assert show.sheet_columns(bare.meta) == ["rgb", "tof", "source"]


# --------------------------------------------------------------------------- the sheet


def _sheet(store, frames, tmp_path, name):
    out = tmp_path / f"{name}.png"
    cfg = compose("show", [f"store={store}", f"frame=[{','.join(frames)}]", f"out={out}",
                           "dpi=40"])
    assert show.run(cfg) == 0
    img = cv2.imread(str(out), cv2.IMREAD_COLOR)
    assert img is not None
    return img[..., ::-1]


def test_contact_sheet_end_to_end(tmp_path, capsys):
    store = _make_store(tmp_path / "s")
    cfg = compose("show", [f"store={store}", "dpi=40"])
    assert show.run(cfg) == 0
    out = store / "contact_sheet.png"
    assert str(out) in capsys.readouterr().out
    img = cv2.imread(str(out), cv2.IMREAD_COLOR)[..., ::-1]

    one = _sheet(store, ["corridor/0"], tmp_path, "one")
    four = _sheet(store, ["corridor/0", "corridor/1", "corridor/0", "corridor/1"], tmp_path,
                  "four")
    assert img.shape[1] == one.shape[1] == four.shape[1]
    row = img.shape[0] - one.shape[0]               # one row per frame, same height each
    assert row >= cfg.panel_height * cfg.dpi
    assert abs(four.shape[0] - one.shape[0] - 3 * row) <= 2
    # a 9-panel row is much wider than tall
    assert img.shape[1] > 5 * row
    # the ToF band is 8 px of 24 px wide: magenta must show up as solid runs in every row
    magenta = (img == MAGENTA).all(axis=-1)
    assert magenta[: img.shape[0] // 2].sum() > 20 and magenta[img.shape[0] // 2:].sum() > 20


def test_sheet_without_lidar_or_teacher(tmp_path, caplog):
    store = _make_store(tmp_path / "s", ("rgb", "tof", "seg", "scan"), lidar=False, n=1)
    out = tmp_path / "x" / "sheet.png"
    assert show.run(compose("show", [f"store={store}", f"out={out}", "dpi=40"])) == 0
    assert "no lidar block" in caplog.text
    img = cv2.imread(str(out))
    # rgb, tof, source, seg: four image panels of 1.6 in (aspect 4:3) plus padding
    assert img.shape[1] == pytest.approx(4 * (1.6 * W / H + 0.12) * 40, abs=2)


def test_run_bad_frame_and_missing_store(tmp_path):
    store = _make_store(tmp_path / "s")
    with pytest.raises(FrameStoreError, match=r"valid sequences.*corridor: 0\.\.1"):
        show.run(compose("show", [f"store={store}", "frame=corridor/5"]))
    from distill.config import ConfigError

    with pytest.raises(ConfigError, match="store="):
        show.run(compose("show", []))
