"""NYU Depth V2 converter on a tiny .mat file built with NYU's HDF5 layout."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest
import scipy.io
import yaml

from distill.config import ConfigError, compose
from distill.core.classes import CLASS_ID, IGNORE_INDEX
from distill.data.convert import nyu
from distill.data.convert.nyu_classes import NYU_CLASS_TABLE, class_of, normalise_name
from distill.data.framestore import FrameRef, FrameStore, FrameStoreError
from distill.data.hybrid import build_target

N, H, W = 3, 12, 16
NAMES = ["wall", "floor", "chair", "window", "person", "ceiling", "door", "zebra lamp xyz"]


def _frames():
    """Asymmetric per-frame patterns (H, W) so that a missed transpose shows up."""
    y, x = np.mgrid[0:H, 0:W]
    rgb = np.stack([(n * 70 + y * 13 + x * 3 + c * 40) % 256
                    for n in range(N) for c in range(3)]).reshape(N, 3, H, W)
    rgb = rgb.transpose(0, 2, 3, 1).astype(np.uint8)               # (N, H, W, 3)
    depth = np.stack([0.5 + n + 0.1 * y + 0.01 * x for n in range(N)]).astype(np.float32)
    depth[0, 2, 5] = 0.0                                           # one missing pixel
    depth[1, 7, 1] = np.nan
    labels = np.zeros((N, H, W), np.uint16)                       # 0 = unlabelled
    labels[:, : H // 2, :] = 1                                     # wall on top
    labels[:, H // 2:, :] = 2                                      # floor below
    labels[:, H // 2:, : W // 4] = 3                               # chair bottom left
    labels[:, 0, :3] = 4                                           # window top-left corner
    labels[1, 3:5, 10:12] = 5                                      # person
    labels[2, 1, 1] = 6                                            # ceiling
    labels[2, 1, 2] = 7                                            # door
    labels[2, 2, 2] = 8                                            # unknown name
    labels[:, H - 1, W - 1] = 0
    return rgb, depth, labels


def _write_mat(path, rgb, depth, labels, names=NAMES):
    with h5py.File(path, "w") as f:
        # MATLAB v7.3 stores column-major: h5py sees (N, 3, W, H) and (N, W, H)
        f["images"] = rgb.transpose(0, 3, 2, 1)
        f["depths"] = depth.transpose(0, 2, 1)
        f["rawDepths"] = np.where(depth > 1.6, depth, 0).transpose(0, 2, 1)  # holes < 1.6 m
        f["labels"] = labels.transpose(0, 2, 1)
        refs = f.create_group("#refs#")
        ref_ds = f.create_dataset("names", (1, len(names)), dtype=h5py.ref_dtype)
        for i, name in enumerate(names):
            chars = refs.create_dataset(f"n{i}", data=np.array([[ord(c)] for c in name],
                                                                np.uint16))
            chars.attrs["MATLAB_class"] = np.bytes_("char")
            ref_ds[0, i] = chars.ref


@pytest.fixture()
def nyu_files(tmp_path):
    rgb, depth, labels = _frames()
    mat = tmp_path / "nyu.mat"
    _write_mat(mat, rgb, depth, labels)
    splits = tmp_path / "splits.mat"
    scipy.io.savemat(splits, {"trainNdxs": np.array([[3], [1]]), "testNdxs": np.array([[2]])})
    return mat, splits, (rgb, depth, labels)


def _cfg(mat, splits, out, *extra):
    return compose("convert_nyu", [f"mat={mat}", f"splits={splits}", f"out={out}",
                                   "camera.width=16", "camera.height=12", "camera.fx=13.0",
                                   "camera.fy=13.0", "camera.cx=7.5", "camera.cy=5.5", *extra])


def test_convert_values_shapes_classes_and_splits(nyu_files, tmp_path, capsys):
    mat, splits, (rgb, depth, labels) = nyu_files
    out = tmp_path / "store"
    assert nyu.run(_cfg(mat, splits, out)) == 0
    assert "frames written" in capsys.readouterr().out

    store = FrameStore(out)
    assert store.sequences == ["train", "test"]
    assert store.meta.splits == {"train": ["train"], "test": ["test"]}
    assert store.camera.size == (H, W) and store.camera.fx == 13.0
    # the labelled depth is ground truth, not ToF: no tof/conf (see the far-depth test)
    assert set(store.meta.modalities) == {"rgb", "gt", "seg"}

    # train = NYU frames 3 and 1 (1-based, in split order), test = frame 2
    for ref, k in ((FrameRef("train", 0), 3), (FrameRef("train", 1), 1), (FrameRef("test", 0), 2)):
        fr = store.read(ref)
        i = k - 1
        assert fr.rgb.shape == (H, W, 3)
        np.testing.assert_array_equal(fr.rgb, rgb[i])
        want = np.nan_to_num(depth[i], nan=0.0)
        np.testing.assert_allclose(fr.gt, want, atol=6e-4)
        assert fr.tof is None and fr.conf is None
    fr0 = store.read(FrameRef("train", 1))                          # NYU frame 1
    assert fr0.gt[2, 5] == 0                                        # missing pixel kept invalid
    assert fr0.gt[3, 7] == pytest.approx(0.5 + 0.3 + 0.07, abs=6e-4)  # row 3, column 7
    seg = fr0.seg
    assert seg[0, 5] == CLASS_ID["wall"] and seg[H - 2, 8] == CLASS_ID["floor"]
    assert seg[H - 2, 1] == CLASS_ID["furniture"] and seg[0, 1] == CLASS_ID["glass"]
    assert seg[H - 1, W - 1] == IGNORE_INDEX
    seg2 = store.read(FrameRef("test", 0)).seg                      # NYU frame 2: person
    assert (seg2[3:5, 10:12] == CLASS_ID["person"]).all()
    seg3 = store.read(FrameRef("train", 0)).seg                     # NYU frame 3
    assert seg3[1, 1] == CLASS_ID["other"] and seg3[1, 2] == CLASS_ID["other"]  # ceiling, door
    assert seg3[2, 2] == CLASS_ID["other"]                          # unknown name -> other

    rows = list(csv.DictReader((out / "train" / "source_index.csv").open()))
    assert [r["nyu_index"] for r in rows] == ["3", "1"]
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_written"] == 3 and rep["sequences"] == {"test": 1, "train": 2}
    assert rep["frames_dropped_total"] == 0
    assert rep["counts"]["unknown_names"] == 1 and rep["counts"]["unknown_name_pixels"] == 1
    assert rep["counts"]["seg_pixels:person"] == 4
    assert rep["counts"]["unlabelled_pixels"] == 3
    assert any("zebra lamp xyz" in n for n in rep["notes"])


def test_yaml_splits_val_limit_raw_depth_and_limit(nyu_files, tmp_path):
    mat, _, (_, depth, _) = nyu_files
    split_yaml = tmp_path / "splits.yaml"
    split_yaml.write_text(yaml.safe_dump({"train": [1], "test": [2, 3]}))
    out = tmp_path / "store"
    cfg = _cfg(mat, split_yaml, out, "val_limit=1", "tof_source=rawDepths", "limit=1")
    assert nyu.run(cfg) == 0
    store = FrameStore(out)
    assert set(store.meta.modalities) == {"rgb", "tof", "conf", "gt", "seg"}
    assert store.meta.splits["val"] == ["test[0:1]"]
    assert [str(r) for r in store.frames("val")] == ["test/000000"]
    fr = store.read(FrameRef("test", 0))                            # NYU frame 2
    assert fr.gt[0, 0] == pytest.approx(1.5, abs=6e-4)               # filled depth is gt
    assert fr.tof[0, 0] == 0 and fr.conf[0, 0] == 0                 # raw hole: tof invalid
    np.testing.assert_array_equal(fr.tof > 0, fr.gt > 1.6 + 1e-3)
    np.testing.assert_array_equal(fr.conf, (fr.tof > 0).astype(np.float32))
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_dropped"] == {"limit": 1}                    # test frame 3 cut by limit


def test_far_depth_gets_a_target_through_gt(tmp_path):
    """NYU depth reaches 10 m: 6 m and 9 m pixels must get a target (gt_d_max, not ToF's 5 m)."""
    rgb, depth, labels = _frames()
    depth[0, 4, 4], depth[0, 5, 9] = 6.0, 9.0
    mat = tmp_path / "far.mat"
    _write_mat(mat, rgb, depth, labels)
    out = tmp_path / "store"
    nyu.run(_cfg(mat, "null", out))
    store = FrameStore(out)
    fr = store.read(FrameRef("all", 0))
    target, align = build_target(fr, None)
    assert align is None
    assert target.mask[4, 4] and target.depth[4, 4] == pytest.approx(6.0, abs=6e-4)
    assert target.mask[5, 9] and target.depth[5, 9] == pytest.approx(9.0, abs=6e-4)
    assert not target.mask[2, 5]                                    # the missing pixel
    assert target.mask.sum() == H * W - 1                           # every other pixel
    rep = json.loads((out / "convert_report.json").read_text())
    assert any("no tof/conf written" in n for n in rep["notes"])


def test_documented_sequences_example_renames_splits(nyu_files, tmp_path):
    """docs/converters.md: sequences={train: trainNdxs, val: testNdxs} on splits.mat."""
    mat, splits, (rgb, _, _) = nyu_files
    out = tmp_path / "store"
    nyu.run(_cfg(mat, splits, out, "sequences={train: trainNdxs, val: testNdxs}"))
    store = FrameStore(out)
    assert store.sequences == ["train", "val"]
    assert store.meta.splits == {"train": ["train"], "val": ["val"]}
    np.testing.assert_array_equal(store.read(FrameRef("val", 0)).rgb, rgb[1])   # NYU frame 2
    np.testing.assert_array_equal(store.read(FrameRef("train", 0)).rgb, rgb[2])  # NYU frame 3
    out2 = tmp_path / "store2"                                       # renamed names work too
    nyu.run(_cfg(mat, splits, out2, "sequences={eval: test}"))
    assert FrameStore(out2).sequences == ["eval"]
    with pytest.raises(ConfigError, match=r"refer to splits \['valNdxs'\].*\['test', 'train'\]"):
        nyu.run(_cfg(mat, splits, tmp_path / "o", "sequences={val: valNdxs}"))


def test_text_splits_and_scaled_intrinsics(nyu_files, tmp_path):
    mat, _, _ = nyu_files
    txt = tmp_path / "splits.txt"
    txt.write_text("# my split\ntrain: 1 2\nval 3\n")
    out = tmp_path / "store"
    nyu.run(compose("convert_nyu", [f"mat={mat}", f"splits={txt}", f"out={out}"]))
    store = FrameStore(out)
    assert store.sequences == ["train", "val"]
    # default 640x480 Kinect intrinsics scaled by 16/640 and 12/480 (pixel centres)
    assert store.camera.fx == pytest.approx(518.857901 / 40)
    assert store.camera.cx == pytest.approx((325.582449 + 0.5) / 40 - 0.5)


def test_errors_name_the_file_and_field(nyu_files, tmp_path):
    mat, splits, (rgb, depth, labels) = nyu_files
    with pytest.raises(ConfigError, match="mat"):
        nyu.run(compose("convert_nyu", [f"splits={splits}", f"out={tmp_path / 'o'}"]))
    bad = tmp_path / "bad.mat"
    with h5py.File(bad, "w") as f:
        f["images"] = rgb.transpose(0, 3, 2, 1)
    with pytest.raises(FrameStoreError, match="no dataset 'depths'"):
        nyu.convert_nyu(bad, splits, tmp_path / "o1")
    over = tmp_path / "over.yaml"
    over.write_text("train: [1, 2]\ntest: [2]\n")
    with pytest.raises(FrameStoreError, match="index 2 is in both"):
        nyu.convert_nyu(mat, over, tmp_path / "o2")
    oob = tmp_path / "oob.yaml"
    oob.write_text("train: [0, 1]\n")
    with pytest.raises(FrameStoreError, match="outside 1..3"):
        nyu.convert_nyu(mat, oob, tmp_path / "o3")
    labels = labels.copy()
    labels[0, 0, 0] = 99
    bad_labels = tmp_path / "labels.mat"
    _write_mat(bad_labels, rgb, depth, labels)
    with pytest.raises(FrameStoreError, match="value 99"):
        nyu.convert_nyu(bad_labels, splits, tmp_path / "o4")


def test_class_table():
    assert class_of("Floor_Mat") == (CLASS_ID["floor"], True)
    assert class_of("night stand")[0] == CLASS_ID["furniture"]
    assert class_of("glass  door")[0] == CLASS_ID["glass"]
    assert class_of("ceiling") == (CLASS_ID["other"], True)
    assert class_of("door") == (CLASS_ID["other"], True)
    assert class_of("hoverboard") == (CLASS_ID["other"], False)
    assert class_of("door", {"door": "wall"}) == (CLASS_ID["wall"], True)
    assert class_of("rug", {"rug": "ignore"}) == (IGNORE_INDEX, True)
    assert all(normalise_name(k) == k for k in NYU_CLASS_TABLE)
