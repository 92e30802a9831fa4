"""LILocBench converter on a tiny folder in the benchmark's layout."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from distill.config import compose
from distill.data.convert import lilocbench
from distill.data.framestore import FrameRef, FrameStore, FrameStoreError

H, W = 6, 8
COLOR_T = ["100.000000000", "100.100000000", "100.200000000", "100.300000000", "100.400000000"]
# depth 100.205 is 5 ms from colour 100.2; 100.4 has no depth (dropped); depth 100.7 has no
# colour partner (counted beyond_skew)
DEPTH_T = ["100.000000000", "100.100000000", "100.205000000", "100.300000000", "100.700000000"]


def color_at(k: int) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    return np.stack([(x * 25 + k) % 256, (y * 40) % 256, np.full_like(x, 30 * k)],
                    -1).astype(np.uint8)


def depth_at(k: int) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    d = (500 + 100 * k + 10 * y + x).astype(np.uint16)
    d[1, 2] = 0
    return d


def _make_camera(root, cam: str, intrinsics: str):
    c, d = root / cam / "color" / "images", root / cam / "depth" / "images"
    c.mkdir(parents=True)
    d.mkdir(parents=True)
    for k, t in enumerate(COLOR_T):
        cv2.imwrite(str(c / f"{t}.png"), cv2.cvtColor(color_at(k), cv2.COLOR_RGB2BGR))
    for k, t in enumerate(DEPTH_T):
        cv2.imwrite(str(d / f"{t}.png"), depth_at(k))
    (c / "README.txt").write_text("not an image")
    (root / cam / "intrinsics.yaml").write_text(intrinsics)


@pytest.fixture()
def seq(tmp_path):
    root = tmp_path / "dynamics_0"
    _make_camera(root, "camera_front",
                 f"width: {W}\nheight: {H}\nK: [6.0, 0, 3.5, 0, 6.5, 2.5, 0, 0, 1]\n")
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(5):
        yaw = 0.2 * k
        lines.append(f"{100 + 0.1 * k + 0.01:.6f} {k} {2 * k} 0 0 0 {math.sin(yaw / 2):.9f} "
                     f"{math.cos(yaw / 2):.9f}")
    (root / "gt_poses.txt").write_text("\n".join(lines) + "\n")
    return root


def test_convert_values_pairs_and_counts(seq, tmp_path, capsys):
    out = tmp_path / "store"
    cfg = compose("convert_lilocbench", [f"root={seq}", f"out={out}", "poses=gt_poses.txt"])
    assert lilocbench.run(cfg) == 0
    assert "no_depth_within_20ms" in capsys.readouterr().out
    store = FrameStore(out)
    assert store.sequences == ["camera_front"]
    assert store.meta.splits == {"test": ["camera_front"]}
    assert store.camera.size == (H, W) and store.camera.fy == 6.5
    assert len(store) == 4
    for k in range(4):
        fr = store.read(FrameRef("camera_front", k))
        np.testing.assert_array_equal(fr.rgb, color_at(k))
        np.testing.assert_allclose(fr.tof, depth_at(k) / 1000.0, atol=1e-6)   # mm -> m
        assert fr.tof[1, 2] == 0 and fr.conf[1, 2] == 0
        assert fr.conf.sum() == H * W - 1                                   # 1 where valid
        assert fr.stamp_ns == 100_000_000_000 + k * 100_000_000
        assert fr.pose == pytest.approx((k, 2 * k, 0.2 * k), abs=1e-6)      # yaw from quat
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_written"] == 4
    assert rep["frames_dropped"] == {"no_depth_within_20ms": 1}            # colour 100.4
    depth = rep["streams"]["camera_front/depth"]
    assert depth["read"] == 5 and depth["matched"] == 4 and depth["beyond_skew"] == 1
    color = rep["streams"]["camera_front/color"]
    assert color["read"] == 5 and color["ignored_files"] == 1 and color["written"] == 4


def test_pose_skew_every_n_and_intrinsics_schemas(seq, tmp_path):
    _make_camera(seq, "camera_left",
                 "color:\n  fx: 6.0\n  fy: 6.5\n  cx: 3.5\n  cy: 2.5\n")   # same K, no size
    out = tmp_path / "store"
    cfg = compose("convert_lilocbench", [f"root={seq}", f"out={out}",
                                         f"poses={seq / 'gt_poses.txt'}", "max_skew_ms.pose=5",
                                         "require_pose=false", "every_n=2"])
    lilocbench.run(cfg)
    store = FrameStore(out)
    assert store.sequences == ["camera_front", "camera_left"]
    assert [len(store.frame_infos(s)) for s in store.sequences] == [2, 2]
    assert all(fi.pose is None for fi in store.frame_infos("camera_left"))   # poses 10 ms off
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["counts"]["written_without_pose"] == 8
    assert rep["frames_dropped"] == {"every_n": 4, "no_depth_within_20ms": 2}
    assert any("no width/height" in n for n in rep["notes"])


def test_errors_name_files(seq, tmp_path):
    _make_camera(seq, "camera_rear", "K: [[9.0, 0, 3.5], [0, 9.0, 2.5], [0, 0, 1]]\n")
    with pytest.raises(FrameStoreError, match="camera_rear/intrinsics.yaml: intrinsics differ"):
        lilocbench.convert_lilocbench(seq, tmp_path / "o1")
    (seq / "camera_rear" / "intrinsics.yaml").write_text("focal: 3\n")
    with pytest.raises(FrameStoreError, match="intrinsics.yaml: expected fx, fy, cx, cy or K"):
        lilocbench.convert_lilocbench(seq, tmp_path / "o2")
    (seq / "bad_poses.txt").write_text("# header\n100.0 1 2 3\n")
    with pytest.raises(FrameStoreError, match="bad_poses.txt:2: expected 'timestamp tx"):
        lilocbench.convert_lilocbench(
            seq, tmp_path / "o3", lilocbench.LilocOptions(cameras=["camera_front"],
                                                          poses="bad_poses.txt"))
    with pytest.raises(Exception, match="root"):
        lilocbench.run(compose("convert_lilocbench", [f"out={tmp_path / 'o4'}"]))


def test_stamp_from_name():
    assert lilocbench.stamp_from_name("1634567890.123456789") == 1634567890123456789
    assert lilocbench.stamp_from_name("12.5") == 12_500_000_000
    assert lilocbench.stamp_from_name("frame_001") is None
