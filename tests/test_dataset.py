"""FrameDataset / MixedDataset over tiny frame stores written by the tests."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

from distill.config import ConfigError, compose
from distill.core.errors import InputError
from distill.data.augment import AugConfig
from distill.data.dataset import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    BatchTally,
    FrameDataset,
    MixedDataset,
    build_dataset,
    make_loader,
)
from distill.data.framestore import (
    Camera,
    FrameRef,
    FrameStore,
    FrameStoreError,
    FrameStoreWriter,
    StoreMeta,
    skip_reason,
)
from distill.data.hybrid import SOURCE_TEACHER, SOURCE_TOF, HybridConfig

H, W = 12, 16
ALL = ("rgb", "tof", "conf", "gt", "teacher", "seg")


def write_store(root: Path, modalities=ALL, n: int = 3, low_conf_frames=(), name="tiny",
                teacher_scale: float = 0.5, splits=None) -> Path:
    """n frames: truth 1..4 m; ToF = truth but 0 in the 4 left columns and confidence 0.2 in
    the 4 right columns; teacher = truth * teacher_scale (relative depth, true scale
    1 / teacher_scale); rgb constant (255, 0, 0); seg = column // 3 (classes 0..5).
    Splits: train = frames 0-1, val = the rest (unless ``splits`` is given)."""
    cam = Camera(W, H, 20.0, 20.0, W / 2, H / 2)
    meta = StoreMeta(name=name, camera=cam, modalities=tuple(modalities),
                     teacher_kind="relative_depth" if "teacher" in modalities else None,
                     sequences=["seq"],
                     splits=splits or {"train": ["seq[0:2]"], "val": ["seq[2:]"]})
    gt = np.linspace(1.0, 4.0, H * W, dtype=np.float32).reshape(H, W)
    tof = gt.copy()
    tof[:, :4] = 0.0
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0] = 255
    seg = np.broadcast_to(np.arange(W) // 3, (H, W)).astype(np.uint8)
    with FrameStoreWriter(root, meta) as w:
        for i in range(n):
            conf = np.full((H, W), 0.9, np.float32)
            conf[:, -4:] = 0.2
            if i in low_conf_frames:
                conf[:] = 0.1
            arrays = {"rgb": rgb, "tof": tof * (1 + 0.1 * i), "conf": conf, "gt": gt,
                      "teacher": gt * teacher_scale * (1 + 0.1 * i), "seg": seg}
            w.write("seq", i, 1000 * i, None, **{m: arrays[m] for m in modalities})
    return root


@pytest.fixture
def store(tmp_path: Path) -> Path:
    return write_store(tmp_path / "store")


def test_item_keys_shapes_dtypes_and_values(store):
    ds = FrameDataset(store, split=None, size=(6, 8), aug=None)
    assert len(ds) == 3
    item = ds[0]
    expect = {"image": ((3, 6, 8), torch.float32), "tof": ((1, 6, 8), torch.float32),
              "conf": ((1, 6, 8), torch.float32), "teacher": ((1, 6, 8), torch.float32),
              "target": ((1, 6, 8), torch.float32), "target_mask": ((1, 6, 8), torch.bool),
              "source": ((1, 6, 8), torch.uint8), "seg": ((6, 8), torch.int64),
              "gt": ((1, 6, 8), torch.float32)}
    for k, (shape, dtype) in expect.items():
        assert tuple(item[k].shape) == shape and item[k].dtype == dtype, k
    # ImageNet normalisation of the constant (255, 0, 0) image
    want = [(1 - IMAGENET_MEAN[0]) / IMAGENET_STD[0], -IMAGENET_MEAN[1] / IMAGENET_STD[1],
            -IMAGENET_MEAN[2] / IMAGENET_STD[2]]
    for c in range(3):
        assert torch.allclose(item["image"][c], torch.tensor(want[c]), atol=1e-6)
    assert item["has_tof"] and item["has_gt"] and item["has_teacher"] and item["align_ok"]
    assert item["align_rule"] == "median" and item["id"] == "seq/000000"
    assert item["scale"] == pytest.approx(2.0, rel=2e-3)  # mm and float16 rounding
    # ToF where valid, the aligned teacher in the 2 left (no ToF) and right (low conf) columns
    assert torch.all(item["source"][0, :, :2] == SOURCE_TEACHER)
    assert torch.all(item["source"][0, :, 2:-2] == SOURCE_TOF)
    assert torch.all(item["source"][0, :, -2:] == SOURCE_TEACHER)
    assert torch.allclose(item["target"], item["gt"], rtol=3e-3)
    assert torch.equal(item["target_mask"], item["target"] > 0)
    assert set(item["seg"].unique().tolist()) <= set(range(6))
    assert item["n_skipped"] == 0 and ds.report()["items"] == 1


def test_splits_and_native_size(store):
    train = FrameDataset(store, split="train", size=None)
    val = FrameDataset(store, split="val", size=None)
    assert len(train) == 2 and len(val) == 1
    assert val[0]["id"] == "seq/000002" and val[0]["image"].shape == (3, H, W)


def test_missing_modalities(tmp_path):
    no_teacher = FrameDataset(write_store(tmp_path / "a", ("rgb", "tof", "conf")), size=None)
    it = no_teacher[0]
    assert not it["has_teacher"] and it["align_rule"] == "none" and it["align_ok"]
    assert torch.all(it["teacher"] == 0) and not it["has_gt"] and torch.all(it["gt"] == 0)
    assert torch.all(it["seg"] == 255)
    assert torch.equal(it["target_mask"][0], (it["tof"][0] > 0) & (it["conf"][0] >= 0.5))
    assert torch.all(it["source"][it["target_mask"]] == SOURCE_TOF)

    gt_only = FrameDataset(write_store(tmp_path / "b", ("rgb", "gt")), size=None)
    it = gt_only[0]
    assert not it["has_tof"] and torch.all(it["conf"] == 0) and it["has_gt"]
    assert torch.equal(it["target"], it["gt"]) and bool(it["target_mask"].all())

    no_conf = FrameDataset(write_store(tmp_path / "c", ("rgb", "tof")), size=None)[0]
    assert torch.all(no_conf["conf"] == 1)
    assert torch.equal(no_conf["target_mask"], no_conf["tof"] > 0)


def test_skip_mode_counts_a_corrupt_png(store):
    p = store / "seq" / "tof" / "000001.png"
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    with pytest.raises(FrameStoreError, match="000001.png"):
        FrameDataset(store, size=None)[1]
    ds = FrameDataset(store, size=None, on_error="skip")
    item = ds[1]
    assert item["id"] == "seq/000002" and item["n_skipped"] == 1
    assert ds[0]["n_skipped"] == 0
    rep = ds.report()
    assert rep["skipped"] == 1 and rep["bad_frames"] == ["seq/000001"]
    assert rep["skip_reasons"] == {"truncated PNG": 1}
    assert rep["items"] == 2
    for i in (0, 2):
        q = store / "seq" / "rgb" / f"{i:06d}.png"
        q.write_bytes(b"not a png")
    with pytest.raises(FrameStoreError, match="none of the 3 frames"):
        FrameDataset(store, size=None, on_error="skip")[0]


def test_skip_reason_is_the_frame_stores(store):
    """A ToF PNG of the wrong dtype: the dataset's reason key is framestore.skip_reason's,
    the same key the store's own report uses ("dtype uint8", not the full sentence)."""
    p = store / "seq" / "tof" / "000001.png"
    assert cv2.imwrite(str(p), np.full((H, W), 7, np.uint8))
    ds = FrameDataset(store, size=None, on_error="skip")
    assert ds[1]["id"] == "seq/000002"
    rep = ds.report()
    msg = ds.bad["seq/000001"]
    assert "dtype uint8, expected uint16" in msg and str(p) in msg
    assert rep["skip_reasons"] == {"dtype uint8": 1} == {skip_reason(msg): 1}
    fs = FrameStore(store, on_error="skip")
    assert fs.read(FrameRef("seq", 1)) is None
    assert fs.report["skipped:dtype uint8"] == 1


def test_alignment_fallback_is_counted(tmp_path):
    root = write_store(tmp_path / "s", low_conf_frames=(2,))
    ds = FrameDataset(root, size=None)
    it = ds[2]
    assert not it["align_ok"] and it["align_rule"] == "skip_teacher" and not it["has_teacher"]
    assert not bool(it["target_mask"].any()) and torch.all(it["teacher"] == 0)
    rep = ds.report()
    assert rep["align_fallbacks"] == 1 and rep["align"] == {"skip_teacher": 1}
    assert rep["align_reasons"] == {"too_few_pixels": 1}

    # last_scale reuses frame 1's fit (its scale is 2 as well)
    last = FrameDataset(root, size=None, hybrid=HybridConfig(fallback="last_scale"))
    it = last[2]
    assert it["align_rule"] == "last_scale" and not it["align_ok"] and it["has_teacher"]
    assert it["scale"] == pytest.approx(last[1]["scale"])
    assert torch.all(it["source"][0] == SOURCE_TEACHER)
    assert last.report()["align"] == {"last_scale": 1, "median": 1}


def test_augmentation_is_seeded_per_epoch(store):
    aug = AugConfig(rotate_p=1.0, scale_p=1.0, hflip_p=0.5)
    a = FrameDataset(store, size=(6, 8), aug=aug, seed=3)
    b = FrameDataset(store, size=(6, 8), aug=aug, seed=3)
    epoch0 = [a[i]["target"] for i in range(3)]
    assert all(torch.equal(b[i]["target"], epoch0[i]) for i in range(3))
    fresh = FrameDataset(store, size=(6, 8), aug=aug, seed=3)
    assert torch.equal(fresh[2]["target"], epoch0[2])   # fetch order does not matter
    assert torch.equal(fresh[0]["target"], epoch0[0])
    a.set_epoch(1)
    assert any(not torch.equal(a[i]["target"], epoch0[i]) for i in range(3))
    a.set_epoch(0)
    assert torch.equal(a[0]["target"], epoch0[0])
    plain = FrameDataset(store, size=(6, 8), aug=AugConfig())
    assert plain.augment is None


def test_build_dataset_from_config_and_loader_with_workers(store):
    cfg = compose("dataset/default", [f"dataset.path={store}", "dataset.split=null",
                                      "dataset.size=[6,8]", "dataset.hybrid.tau=0.5",
                                      "dataset.loader.batch_size=2",
                                      "dataset.loader.drop_last=false"]).dataset
    ds = build_dataset(cfg, compose("aug/deploy").aug)
    assert isinstance(ds, FrameDataset) and ds.augment is not None and len(ds) == 3
    loader = make_loader(ds, cfg.loader, shuffle=False)
    assert loader.num_workers == 2
    tally = BatchTally()
    ids = []
    for batch in loader:
        assert batch["image"].shape[1:] == (3, 6, 8)
        tally.update(batch)
        ids += batch["id"]
    assert ids == ["seq/000000", "seq/000001", "seq/000002"]
    rep = tally.report()
    assert rep["items"] == 3 and rep["skipped"] == 0 and rep["align"] == {"median": 3}
    # the work happened in the workers: the main process's counts stay at zero (documented)
    assert ds.report()["items"] == 0
    assert sum(rep["target_fraction"].values()) == pytest.approx(1.0)

    val = build_dataset(cfg, None, split=cfg.val_split)
    assert len(val) == 1 and val.augment is None

    mixed = compose("dataset/default", [
        f"dataset.mix=[{{path:'{store}',weight:3.0}},{{path:'{store}',weight:1.0,split:val}}]",
        "dataset.mix_length=8", "dataset.size=null"]).dataset
    mix = build_dataset(mixed)
    assert isinstance(mix, MixedDataset) and len(mix) == 8
    assert [len(d) for d in mix.datasets] == [2, 1] and mix.weights.tolist() == [0.75, 0.25]


def test_mixed_dataset_weights_and_epochs(tmp_path):
    a = FrameDataset(write_store(tmp_path / "a", name="corridor"), size=None)
    b = FrameDataset(write_store(tmp_path / "b", name="nyu", n=2), size=None)
    mix = MixedDataset([a, b], [3.0, 1.0], length=4000, seed=0)
    plan = mix.planned()
    assert plan["corridor"] + plan["nyu"] == 4000
    assert plan["corridor"] / 4000 == pytest.approx(0.75, abs=0.03)
    # frames of a dataset are used round-robin over permutations: counts differ by <= 1
    idx_a = mix._index[mix._which == 0]
    assert np.ptp(np.bincount(idx_a, minlength=3)) <= 1
    # deterministic per epoch, different across epochs
    same = MixedDataset([a, b], [3.0, 1.0], length=4000, seed=0)
    assert np.array_equal(same._which, mix._which)
    same.set_epoch(1)
    assert not np.array_equal(same._which, mix._which)

    small = MixedDataset([a, b], [1.0, 1.0], seed=1)
    assert len(small) == 5
    items = [small[i] for i in range(len(small))]
    assert {it["dataset"] for it in items} <= {"corridor", "nyu"}
    for it in items:
        assert it["dataset_index"] == ["corridor", "nyu"].index(it["dataset"])
    rep = small.report()
    assert rep["served"] == rep["planned"] and sum(rep["served"].values()) == 5
    assert rep["weights"] == {"corridor": 0.5, "nyu": 0.5}
    twin = MixedDataset([a, a], [1.0, 1.0])
    assert twin.names == ["corridor", "corridor#2"]
    with pytest.raises(ValueError, match="weights"):
        MixedDataset([a, b], [1.0, -1.0])


def test_store_instance_and_unknown_split(store):
    ds = FrameDataset(FrameStore(store), split="val", size=None)
    assert ds[0]["id"] == "seq/000002"
    with pytest.raises(FrameStoreError, match="no split"):
        FrameDataset(store, split="test")


def test_config_builds_train_and_val_splits_and_checks_loader_keys(store):
    """The composed default config: ``split`` trains, ``val_split`` validates; the two hold
    disjoint frames. A typo in ``dataset.loader`` fails in build_dataset, before any read."""
    cfg = compose("dataset/default", [f"dataset.path={store}", "dataset.size=null"]).dataset
    assert (cfg.split, cfg.val_split) == ("train", "val")
    train = build_dataset(cfg)
    val = build_dataset(cfg, split=cfg.val_split)
    assert [str(r) for r in train.refs] == ["seq/000000", "seq/000001"]
    assert [str(r) for r in val.refs] == ["seq/000002"]
    assert val[0]["id"] == "seq/000002" and train.split == "train" and val.split == "val"
    bad = compose("dataset/default", [f"dataset.path={store}",
                                      "+dataset.loader.batchsize=2"]).dataset
    with pytest.raises(ConfigError, match=r"dataset\.loader: unknown keys \['batchsize'\]"):
        build_dataset(bad)


def test_last_scale_lookback_stays_inside_the_split(tmp_path):
    """Train = frames 2-3, val = frames 0-1. Frame 2 cannot align on its own (low confidence):
    last_scale must not borrow val frame 1's fit, so it skips the teacher; over all frames
    (split None) frame 1 is in the dataset and is used."""
    root = write_store(tmp_path / "s", n=4, low_conf_frames=(2,),
                       splits={"train": ["seq[2:]"], "val": ["seq[0:2]"]})
    hyb = HybridConfig(fallback="last_scale")
    train = FrameDataset(root, split="train", size=None, hybrid=hyb)
    reads = []
    orig = train.store.read
    train.store.read = lambda ref, mods=None: reads.append(str(ref)) or orig(ref, mods)
    it = train[0]
    assert it["id"] == "seq/000002" and it["align_rule"] == "skip_teacher"
    assert not it["has_teacher"]
    assert train.report()["align_reasons"] == {"too_few_pixels; no_previous_scale": 1}
    assert reads == ["seq/000002"]                      # no val frame was read
    everything = FrameDataset(root, split=None, size=None, hybrid=hyb)
    it = everything[2]
    assert it["align_rule"] == "last_scale" and it["has_teacher"]
    assert it["scale"] == pytest.approx(everything[1]["scale"])


def test_lookback_read_failure_is_counted_once(tmp_path):
    """Frame 1's ToF is corrupt, frame 2 cannot align alone. In skip mode the lookback from
    frame 2 passes over frame 1 (recorded once, reason kept) to frame 0's fit; the store
    (passed in skip mode) does not count it again, and frame 1 is never read a second time.
    In raise mode the corrupt frame is an error naming the file."""
    root = write_store(tmp_path / "s", low_conf_frames=(2,))
    p = root / "seq" / "tof" / "000001.png"
    p.write_bytes(p.read_bytes()[:40])
    hyb = HybridConfig(fallback="last_scale")
    fs = FrameStore(root, on_error="skip")
    ds = FrameDataset(fs, split=None, size=None, hybrid=hyb, on_error="skip")
    reads = []
    orig = ds.store.read
    ds.store.read = lambda ref, mods=None: reads.append(str(ref)) or orig(ref, mods)
    it = ds[2]
    assert it["align_rule"] == "last_scale" and it["id"] == "seq/000002"
    assert it["scale"] == pytest.approx(ds[0]["scale"])
    rep = ds.report()
    assert rep["lookback_read_errors"] == 1 and rep["read_errors"] == 1
    assert rep["bad_frames"] == ["seq/000001"] and rep["skipped"] == 0
    assert fs.report.get("skipped", 0) == 0
    it = ds[1]                                          # replaced by frame 2, not re-read
    assert it["id"] == "seq/000002" and it["n_skipped"] == 1
    rep = ds.report()
    assert rep["lookback_read_errors"] == 1 and rep["read_errors"] == 1
    assert rep["skipped"] == 1 and rep["skip_reasons"] == {"truncated PNG": 1}
    assert reads.count("seq/000001") == 1

    strict = FrameDataset(root, split=None, size=None, hybrid=hyb)
    with pytest.raises(FrameStoreError, match="000001.png"):
        strict[2]


def test_epoch_index_keys_equal_set_epoch(store, tmp_path):
    """Persistent loader workers get (epoch, index) keys instead of a per-epoch copy."""
    aug = AugConfig(rotate_p=1.0, scale_p=1.0, hflip_p=0.5)
    ds = FrameDataset(store, size=(6, 8), aug=aug, seed=3)
    keyed = ds[(1, 2)]["target"]
    assert ds.epoch == 0  # a keyed read does not change the dataset's own epoch
    ds.set_epoch(1)
    assert torch.equal(ds[2]["target"], keyed)
    a = FrameDataset(write_store(tmp_path / "a", name="corridor"), size=None)
    b = FrameDataset(write_store(tmp_path / "b", name="nyu", n=2), size=None)
    mix = MixedDataset([a, b], [1.0, 1.0], seed=1)
    keyed_mix = [mix[(3, i)]["id"] for i in range(len(mix))]
    other = MixedDataset([a, b], [1.0, 1.0], seed=1)
    other.set_epoch(3)
    assert [other[i]["id"] for i in range(len(other))] == keyed_mix


def test_glass_aware_targets_need_labels_and_a_camera_height_unless_auto(tmp_path):
    # true: a store that cannot give glass-aware targets is refused by name; auto (a route
    # phase on a user's recording): such a store trains on the plain targets
    no_seg = write_store(tmp_path / "no_seg", ("rgb", "tof", "conf", "teacher"))
    with pytest.raises(InputError, match="glass_contact needs labels"):
        FrameDataset(no_seg, size=None, hybrid=HybridConfig(glass_contact=True))
    ds = FrameDataset(no_seg, size=None, hybrid=HybridConfig(glass_contact="auto"))
    assert not ds.glass_contact and ds[0]["has_teacher"]
    flat = FrameDataset(write_store(tmp_path / "flat"), size=None,   # T_base_camera = I
                        hybrid=HybridConfig(glass_contact="auto"))
    assert not flat.glass_contact
    raised = write_store(tmp_path / "raised")
    meta = raised / "dataset.yaml"
    data = yaml.safe_load(meta.read_text())
    data["T_base_camera"][2][3] = 0.35
    meta.write_text(yaml.safe_dump(data))
    assert FrameDataset(raised, size=None, hybrid=HybridConfig(glass_contact="auto")).glass_contact
    with pytest.raises(InputError, match="true, false or auto"):
        HybridConfig(glass_contact="yes")
