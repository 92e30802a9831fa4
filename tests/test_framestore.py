"""Frame store: round trip, dataset.yaml validation and every kind of bad file."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml
from conftest import H, W, frame_arrays, make_meta

from distill.data.framestore import (
    FrameRef,
    FrameStore,
    FrameStoreError,
    FrameStoreWriter,
    depth_to_mm,
    mm_to_depth,
)


def test_round_trip_keeps_values_in_si_units(tiny_store):
    store = FrameStore(tiny_store)
    assert len(store) == 4 and store.sequences == ["seq"]
    fr = store.read(FrameRef("seq", 2))
    a = frame_arrays(2)
    assert np.array_equal(fr.rgb, a["rgb"])
    assert np.abs(fr.tof - a["tof"]).max() <= 0.0005 + 1e-6  # millimetre quantisation
    assert (fr.tof[0] == 0).all()  # invalid stays invalid
    assert np.abs(fr.conf - a["conf"]).max() <= 0.5 / 255 + 1e-6
    assert np.array_equal(fr.seg, a["seg"])
    assert np.allclose(fr.teacher, a["teacher"], rtol=1e-3)
    assert fr.scan.dtype == np.float32 and np.array_equal(fr.scan, a["scan"])
    assert fr.pose == pytest.approx((0.2, 0.0, 0.0)) and fr.stamp_ns == 66_000_000


def test_splits_with_slices(tiny_store):
    store = FrameStore(tiny_store)
    assert [r.index for r in store.frames("train")] == [0, 1]
    assert [r.index for r in store.frames("val")] == [2, 3]
    with pytest.raises(FrameStoreError, match="no split 'test'"):
        store.frames("test")


def test_depth_encoding_marks_bad_values_invalid():
    d = np.array([1.2344, 0.0, -1.0, np.nan, np.inf, 70.0], np.float32)
    mm = depth_to_mm(d)
    assert mm.tolist() == [1234, 0, 0, 0, 0, 0]
    assert mm_to_depth(mm)[0] == pytest.approx(1.234)


def _edit_meta(root, **changes):
    path = root / "dataset.yaml"
    d = yaml.safe_load(path.read_text())
    for k, v in changes.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    path.write_text(yaml.safe_dump(d))


@pytest.mark.parametrize("change, message", [
    ({"cameras": None}, "missing required field 'cameras'"),
    ({"teacher": {"kind": "depth_ish"}}, "teacher.kind must be one of"),
    ({"classes": ["floor", "wall"]}, "field 'classes' must be"),
    ({"modalities": ["rgb", "lidar"]}, "field 'modalities'"),
    ({"splits": {"train": ["nope"]}}, "entry 'nope' must be a listed sequence"),
    ({"format_version": 7}, "format_version 7 is not supported"),
])
def test_dataset_yaml_validation_names_the_field(tiny_store, change, message):
    _edit_meta(tiny_store, **change)
    with pytest.raises(FrameStoreError, match=message) as e:
        FrameStore(tiny_store)
    assert "dataset.yaml" in str(e.value)


def test_missing_store_and_missing_index(tmp_path, tiny_store):
    with pytest.raises(FrameStoreError, match="not a frame store"):
        FrameStore(tmp_path / "nothing")
    (tiny_store / "seq" / "frames.csv").unlink()
    with pytest.raises(FrameStoreError, match="frames.csv: missing"):
        FrameStore(tiny_store)


def _write_bytes(path, data):
    path.write_bytes(data)


@pytest.mark.parametrize("damage, message", [
    ("missing", "file is missing"),
    ("truncated", "truncated PNG"),
    ("garbage", "not a PNG file"),
    ("size", "shape (6, 8), expected (12, 16)"),
    ("dtype", "dtype uint8, expected uint16"),
])
def test_bad_files_are_named(tiny_store, damage, message):
    import cv2

    path = tiny_store / "seq" / "tof" / "000001.png"
    if damage == "missing":
        path.unlink()
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:-30])
    elif damage == "garbage":
        path.write_bytes(b"hello, not an image")
    elif damage == "size":
        cv2.imwrite(str(path), np.zeros((6, 8), np.uint16))
    elif damage == "dtype":
        cv2.imwrite(str(path), np.zeros((H, W), np.uint8))
    store = FrameStore(tiny_store)
    with pytest.raises(FrameStoreError, match=re.escape(message)) as e:
        store.read(FrameRef("seq", 1))
    assert str(path) in str(e.value)
    store.read(FrameRef("seq", 0))  # the others are fine


def test_bad_seg_ids_and_truncated_npy(tiny_store):
    import cv2

    seg = np.full((H, W), 9, np.uint8)
    cv2.imwrite(str(tiny_store / "seq" / "seg" / "000000.png"), seg)
    p = tiny_store / "seq" / "teacher" / "000002.npy"
    p.write_bytes(p.read_bytes()[:40])
    store = FrameStore(tiny_store)
    with pytest.raises(FrameStoreError, match=r"class ids \[9\]"):
        store.read(FrameRef("seq", 0))
    with pytest.raises(FrameStoreError, match="corrupt or truncated .npy"):
        store.read(FrameRef("seq", 2))


def test_skip_mode_counts_bad_frames(tiny_store):
    p = tiny_store / "seq" / "rgb" / "000003.png"
    p.write_bytes(p.read_bytes()[:-20])
    store = FrameStore(tiny_store, on_error="skip")
    counts = store.validate()
    assert counts == {"ok": 3, "bad": 1}
    assert store.report["skipped"] == 1
    assert store.skipped[0][0] == "seq/000003" and "truncated PNG" in store.skipped[0][1]


def test_writer_refuses_wrong_shapes_missing_modalities_and_existing_store(tmp_path):
    root = tmp_path / "w"
    w = FrameStoreWriter(root, make_meta())
    arrays = frame_arrays(0)
    with pytest.raises(FrameStoreError, match="modalities \\['scan'\\] are declared"):
        w.write("seq", 0, 0, **{k: v for k, v in arrays.items() if k != "scan"})
    with pytest.raises(FrameStoreError, match="tof has shape"):
        w.write("seq", 0, 0, **{**arrays, "tof": np.zeros((3, 3), np.float32)})
    w.write("seq", 0, 0, **arrays)
    w.close()
    with pytest.raises(FrameStoreError, match="exists already"):
        FrameStoreWriter(root, make_meta())


def test_jpeg_rgb_store(tmp_path):
    meta = make_meta(modalities=("rgb", "tof"))
    meta.rgb_ext = ".jpg"
    with FrameStoreWriter(tmp_path / "j", meta) as w:
        a = frame_arrays(0)
        w.write("seq", 0, 0, rgb=np.full((H, W, 3), 120, np.uint8), tof=a["tof"])
    store = FrameStore(tmp_path / "j")
    fr = store.read(FrameRef("seq", 0))
    assert np.abs(fr.rgb.astype(int) - 120).max() <= 3 and fr.gt is None
    p = tmp_path / "j" / "seq" / "rgb" / "000000.jpg"
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(FrameStoreError, match="truncated JPEG"):
        store.read(FrameRef("seq", 0))
