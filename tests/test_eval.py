"""``distill eval``: every predictor source, hand-computed metrics, outputs and errors."""

from __future__ import annotations

import json
import math
import warnings

import cv2
import numpy as np
import pytest
import torch
from conftest import H, W, frame_arrays, make_meta

from distill.cli.main import main
from distill.config import ConfigError, compose
from distill.core.metrics import DEPTH_KEYS
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.data.dataset import FrameDataset
from distill.data.framestore import FrameStoreWriter
from distill.eval.evaluate import (
    EvalConfig,
    band_name,
    eigen_mask,
    eval_dataset,
    evaluate,
    markdown,
    write_outputs,
)
from distill.eval.predictors import (
    CheckpointPredictor,
    OnnxPredictor,
    SavedPredictor,
    TeacherPredictor,
    build_predictor,
)
from distill.train.trainer import train

STABLE_KEYS = {"source", "data", "frames", "bad_frames_skipped", "truth", "depth", "bands",
               "regions", "seg", "worst", "config", "run"}


# --------------------------------------------------------------------------- helpers


def write_store(root, frames, modalities=("rgb", "gt", "seg")):
    """A one-sequence store ``seq`` from per-frame dicts (missing rgb/seg get defaults)."""
    meta = make_meta(modalities=modalities)
    with FrameStoreWriter(root, meta) as w:
        for i, arrays in enumerate(frames):
            a = {"rgb": np.full((H, W, 3), 40 * i, np.uint8)}
            if "seg" in modalities:
                a["seg"] = np.zeros((H, W), np.uint8)
            a.update(arrays)
            w.write("seq", i, i * 33_000_000, None, **a)
    return root


def write_predictions(root, depths, segs=None, dtype=np.float32):
    """``<root>/seq/NNNNNN.npy`` (metres) and optional ``NNNNNN.seg.png`` labels."""
    (root / "seq").mkdir(parents=True, exist_ok=True)
    for i, d in depths.items():
        np.save(root / "seq" / f"{i:06d}.npy", np.asarray(d).astype(dtype))
    for i, s in (segs or {}).items():
        assert cv2.imwrite(str(root / "seq" / f"{i:06d}.seg.png"), np.asarray(s, np.uint8))
    return root


def full(value):
    return np.full((H, W), value, np.float32)


def run_saved(store, preds, split=None, batch_size=8, **cfg):
    predictor = SavedPredictor(preds)
    ds = FrameDataset(store, split=split, size=None)
    return evaluate(predictor, ds, EvalConfig(**cfg), batch_size=batch_size,
                    progress=False), predictor


# --------------------------------------------------------------------------- 1. by hand


def test_depth_metrics_by_hand_are_per_image_means(tmp_path):
    gt0 = full(1.0)
    gt0[:, W // 2:] = 2.0                 # left half 1 m, right half 2 m
    gt2 = np.zeros((H, W), np.float32)
    gt2[:3] = 2.0                         # 48 truth pixels only
    store = write_store(tmp_path / "store", [{"gt": gt0}, {"gt": full(3.0)}, {"gt": gt2}])
    preds = tmp_path / "preds"
    write_predictions(preds, {0: 2 * gt0}, dtype=np.float16)  # float16 files are read too
    write_predictions(preds, {1: full(3.0), 2: full(2.2)})
    r, predictor = run_saved(store, preds, batch_size=2, bands=[])  # frames span two batches
    d = r["depth"]
    # frame 0: pred 2 g -> abs_rel 1, rmse sqrt((1 + 4) / 2), mae 1.5, delta1 0, sq_rel 1.5
    # frame 1: exact; frame 2: +0.2 m on 2 m -> abs_rel 0.1, rmse = mae = 0.2, delta1 1
    assert d["abs_rel"] == pytest.approx((1.0 + 0.0 + 0.1) / 3, rel=1e-5)
    assert d["rmse"] == pytest.approx((math.sqrt(2.5) + 0.0 + 0.2) / 3, rel=1e-5)
    assert d["mae"] == pytest.approx((1.5 + 0.0 + 0.2) / 3, rel=1e-5)
    assert d["delta1"] == pytest.approx(2 / 3)
    assert d["sq_rel"] == pytest.approx((1.5 + 0.0 + 0.02) / 3, rel=1e-5)
    pixel_mean = (192 * 1.0 + 48 * 0.1) / (192 + 192 + 48)
    assert abs(d["abs_rel"] - pixel_mean) > 0.05  # not a mean over pixels
    assert d["images"] == 3 and d["skipped"] == 0
    assert r["frames"] == 3 and r["truth"] == {"gt": 3, "tof": 0, "none": 0}
    assert [w["id"] for w in r["worst"]] == ["seq/000000", "seq/000002", "seq/000001"]
    assert r["worst"][0]["rmse"] == pytest.approx(math.sqrt(2.5), rel=1e-5)
    assert predictor.describe() == {"kind": "predictions", "path": str(preds),
                                    "missing_files": 0}
    (preds / "predictions.yaml").write_text("name: my-model\n")
    assert SavedPredictor(preds).name == "my-model"


def test_regions_floor_and_tof_holes_with_rel10_by_hand(tmp_path):
    """Floor pixels (true label) and ToF holes (where the runtime fills), each in a band."""
    gt = full(2.0)
    gt[:, :4] = 4.0                        # beyond the 0.3-2.5 m band: never counted
    seg = np.ones((H, W), np.uint8)        # wall
    seg[H // 2:] = 0                       # the bottom half is floor
    tof = full(2.0)
    conf = full(1.0)
    conf[:, W // 2:] = 0.0                 # the right half is a ToF hole
    pred = full(2.0)
    pred[H // 2:, 4:8] = 1.7               # 15 % short on part of the floor (valid ToF)
    pred[:H // 2, W // 2:] = 2.1           # 5 % long on the wall in the holes
    store = write_store(tmp_path / "store", [{"gt": gt, "seg": seg, "tof": tof, "conf": conf}],
                        modalities=("rgb", "gt", "seg", "tof", "conf"))
    preds = write_predictions(tmp_path / "preds", {0: pred})
    r, _ = run_saved(store, preds, bands=[],
                     regions={"floor": [0.3, 2.5], "tof_holes": [0.3, 2.5]})
    floor, holes = r["regions"]["floor"], r["regions"]["tof_holes"]
    assert floor["band"] == [0.3, 2.5]
    # floor in band: rows H/2.., columns 4..15 (12 columns), of which 4 are 15 % short
    assert floor["rel10"] == pytest.approx(8 / 12) and floor["delta1"] == pytest.approx(1.0)
    # holes in band: columns W/2.. (all rows); the top half 5 % long, the bottom exact
    assert holes["rel10"] == pytest.approx(1.0)
    assert holes["abs_rel"] == pytest.approx(0.5 * 0.05, rel=1e-4)
    # the whole image: the 4 m columns (predicted 2 m) and the short floor are off by > 10 %
    assert r["depth"]["rel10"] == pytest.approx(1 - (H * 4 + H // 2 * 4) / (H * W), rel=1e-6)
    text = markdown(r, "regions")
    assert "| floor, 0.3-2.5 |" in text and "66.7%" in text
    with pytest.raises(ConfigError, match="metrics.regions: 'glass' is not one of"):
        EvalConfig(regions={"glass": [0.3, 2.5]})
    with pytest.raises(ConfigError, match="metrics.regions.floor: expected a band"):
        EvalConfig(regions={"floor": [2.5, 0.3]})


def test_eigen_crop_and_max_frames_in_evaluate(tmp_path):
    gt = full(2.0)
    pred = full(2.0)
    pred[0, :] = 5.0          # outside the crop at 12 x 16 (row 0, cols 0 and 15)
    pred[:, 0] = 5.0
    pred[:, -1] = 5.0
    store = write_store(tmp_path / "store", [{"gt": gt}, {"gt": gt}])
    preds = write_predictions(tmp_path / "preds", {0: pred, 1: full(3.0)})
    cropped, _ = run_saved(store, preds, eigen_crop=True, max_frames=1)
    assert cropped["frames"] == 1 and cropped["depth"]["images"] == 1
    assert cropped["depth"]["rmse"] == pytest.approx(0.0, abs=1e-6)
    whole, _ = run_saved(store, preds, max_frames=1)
    assert whole["depth"]["rmse"] > 1.0


# --------------------------------------------------------------------------- 2. no truth


def test_frames_without_truth_or_prediction_are_skipped_not_nan(tmp_path):
    store = write_store(tmp_path / "store",
                        [{"gt": full(2.0)}, {"gt": full(0.0)}, {"gt": full(1.0)}])
    preds = write_predictions(tmp_path / "preds", {0: full(2.5), 1: full(1.0)})  # 2 missing
    r, predictor = run_saved(store, preds)
    d = r["depth"]
    assert d["images"] == 1 and d["skipped"] == 2
    assert d["abs_rel"] == pytest.approx(0.25, rel=1e-5) and d["mae"] == pytest.approx(0.5)
    assert all(math.isfinite(d[k]) for k in DEPTH_KEYS)
    assert predictor.describe()["missing_files"] == 1
    json.dumps({k: v for k, v in r.items() if k != "_worst_images"}, allow_nan=False)


def test_missing_prediction_counted_through_the_cli(tmp_path):
    store = write_store(tmp_path / "store", [{"gt": full(2.0)}, {"gt": full(1.0)}])
    preds = write_predictions(tmp_path / "preds", {0: full(2.5)})
    out = tmp_path / "out"
    assert main(["eval", f"predictions={preds}", f"data={store}", "split=null", f"out={out}",
                 "progress=false"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["source"] == {"kind": "predictions", "path": str(preds), "missing_files": 1}
    assert m["frames"] == 2 and m["depth"]["images"] == 1 and m["depth"]["skipped"] == 1
    assert m["depth"]["abs_rel"] == pytest.approx(0.25, rel=1e-5)
    assert m["data"] == {"paths": [str(store)], "split": None}


def test_truth_gt_on_a_store_without_gt_gives_none_everywhere(tmp_path):
    frames = [{"tof": full(2.0), "conf": full(1.0)} for _ in range(2)]
    store = write_store(tmp_path / "store", frames, modalities=("rgb", "tof", "conf"))
    preds = write_predictions(tmp_path / "preds", {0: full(2.0), 1: full(2.0)})
    r, _ = run_saved(store, preds, truth="gt")
    assert r["truth"] == {"gt": 0, "tof": 0, "none": 2}
    assert r["depth"]["images"] == 0 and r["depth"]["skipped"] == 2
    assert all(r["depth"][k] is None for k in DEPTH_KEYS)
    assert r["seg"] is None and r["worst"] == []
    out = tmp_path / "out"
    out.mkdir()
    (out / "worst_frames.png").write_bytes(b"an earlier run's picture")
    write_outputs(r, out, "empty")
    m = json.loads((out / "metrics.json").read_text())
    assert m["depth"]["rmse"] is None and "_worst_images" not in m
    assert "| - | - |" in (out / "metrics.md").read_text()
    assert not (out / "worst_frames.png").exists()   # the stale picture is not passed off


def test_tof_truth_uses_only_valid_tof_pixels(tmp_path):
    tof, conf = full(2.0), full(0.9)
    conf[0:2] = 0.2            # below tau = 0.5
    tof[2:4] = 6.0             # beyond d_max = 5 m
    pred = full(2.5)
    pred[0:4] = 9.0            # wrong, but on invalid ToF pixels
    store = write_store(tmp_path / "store", [{"tof": tof, "conf": conf}],
                        modalities=("rgb", "tof", "conf"))
    preds = write_predictions(tmp_path / "preds", {0: pred})
    for truth in ("auto", "tof"):
        r, _ = run_saved(store, preds, truth=truth)
        assert r["truth"] == {"gt": 0, "tof": 1, "none": 0}
        assert r["depth"]["mae"] == pytest.approx(0.5, rel=1e-5)
        assert r["depth"]["abs_rel"] == pytest.approx(0.25, rel=1e-5)


# --------------------------------------------------------------------------- 3. bands


def test_range_bands_use_only_truth_inside_lo_hi(tmp_path):
    gt = np.zeros((H, W), np.float32)
    for k, v in enumerate((0.3, 0.5, 1.0, 2.0)):  # four column blocks
        gt[:, 4 * k:4 * k + 4] = v
    store = write_store(tmp_path / "store", [{"gt": gt}, {"gt": full(2.0)}])
    preds = write_predictions(tmp_path / "preds", {0: gt + 0.1, 1: full(2.1)})
    r, _ = run_saved(store, preds, bands=[[0.3, 1.0], [0.25, 2]])
    assert set(r["bands"]) == {"0.3-1.0", "0.25-2.0"}
    near = r["bands"]["0.3-1.0"]  # 0.3 and 0.5 m count; 1.0 (hi is exclusive) and 2.0 not
    assert near["abs_rel"] == pytest.approx((0.1 / 0.3 + 0.1 / 0.5) / 2, rel=1e-4)
    assert near["mae"] == pytest.approx(0.1, rel=1e-4)
    assert near["rmse"] == pytest.approx(0.1, rel=1e-4)
    assert near["delta1"] == pytest.approx(0.5)  # ratio 1.33 fails, 1.2 passes
    assert near["images"] == 1 and near["skipped"] == 1  # frame 1 has no truth below 1 m
    wide = r["bands"]["0.25-2.0"]
    assert wide["abs_rel"] == pytest.approx((0.1 / 0.3 + 0.1 / 0.5 + 0.1 / 1.0) / 3, rel=1e-4)
    whole = r["depth"]
    per_frame0 = (0.1 / 0.3 + 0.1 / 0.5 + 0.1 / 1.0 + 0.1 / 2.0) / 4
    assert whole["abs_rel"] == pytest.approx((per_frame0 + 0.05) / 2, rel=1e-4)
    assert whole["images"] == 2 and whole["delta1"] == pytest.approx((0.75 + 1.0) / 2)
    md = markdown({**r, "source": {}}, "bands")
    assert "| 0.3-1.0 |" in md and "| 0.25-2.0 |" in md


def test_band_name():
    assert band_name([0.25, 2]) == "0.25-2.0"
    assert band_name([0.3, 1.0]) == "0.3-1.0"
    assert band_name((1, 3)) == "1.0-3.0"


# --------------------------------------------------------------------------- 4. alignment


def test_median_and_lsq_alignment(tmp_path):
    rng = np.random.default_rng(3)
    gt = (rng.integers(500, 3000, (H, W)) / 1000.0).astype(np.float32)  # whole mm
    store = write_store(tmp_path / "store", [{"gt": gt}])
    preds = write_predictions(tmp_path / "preds", {0: 3.0 * gt})
    none, _ = run_saved(store, preds, alignment="none", max_depth=20.0)
    median, _ = run_saved(store, preds, alignment="median", max_depth=20.0)
    assert none["depth"]["abs_rel"] == pytest.approx(2.0, rel=1e-5)
    assert median["depth"]["abs_rel"] == pytest.approx(0.0, abs=1e-5)
    assert median["config"]["alignment"] == "median"
    affine = write_predictions(tmp_path / "affine", {0: 2.0 * gt + 1.0})
    lsq, _ = run_saved(store, affine, alignment="lsq")
    assert lsq["depth"]["rmse"] == pytest.approx(0.0, abs=1e-4)
    assert run_saved(store, affine)[0]["depth"]["rmse"] > 1.0


# --------------------------------------------------------------------------- 5. seg


def _seg_case():
    target = np.zeros((H, W), np.uint8)
    target[6:] = 1
    target[:, 0] = 255           # ignored column
    pred = np.zeros((H, W), np.uint8)
    pred[4:] = 1                 # rows 4-5 wrongly "wall"
    pred[:, 0] = 2               # "person" predicted on ignored pixels only
    return target, pred


def test_segmentation_from_saved_labels_by_hand(tmp_path):
    target, pred = _seg_case()
    store = write_store(tmp_path / "store", [{"gt": full(1.0), "seg": target},
                                             {"gt": full(1.0), "seg": target}])
    preds = write_predictions(tmp_path / "preds", {0: full(1.0), 1: full(1.0)},
                              segs={0: pred, 1: target})
    r, _ = run_saved(store, preds)
    s = r["seg"]
    # 15 kept columns: frame 0 floor truth 90 / pred 60, wall truth 90 / pred 120;
    # frame 1 exact. floor: tp 150, union 180; wall: tp 180, union 210
    assert s["iou"]["floor"] == pytest.approx(150 / 180)
    assert s["iou"]["wall"] == pytest.approx(180 / 210)
    assert s["iou"]["person"] is None  # only predicted on ignored pixels
    assert s["miou"] == pytest.approx((150 / 180 + 180 / 210) / 2)
    assert s["pixel_acc"] == pytest.approx(330 / 360)


def test_no_seg_without_saved_labels(tmp_path):
    target, _ = _seg_case()
    store = write_store(tmp_path / "store", [{"gt": full(1.0), "seg": target}])
    preds = write_predictions(tmp_path / "preds", {0: full(1.0)})
    assert run_saved(store, preds)[0]["seg"] is None


def test_seg_metrics_do_not_depend_on_batch_size(tmp_path):
    target, pred = _seg_case()
    store = write_store(tmp_path / "store", [{"gt": full(1.0), "seg": target},
                                             {"gt": full(1.0), "seg": target}])
    preds = write_predictions(tmp_path / "preds", {0: full(1.0), 1: full(1.0)},
                              segs={0: pred})  # frame 1 has no labels
    one, _ = run_saved(store, preds, batch_size=1)
    two, _ = run_saved(store, preds, batch_size=2)
    assert one["seg"] is not None
    assert two["seg"] == one["seg"]


# --------------------------------------------------------------------------- 6. eigen crop


def test_eigen_mask_at_nyu_and_scaled_sizes():
    m = eigen_mask(480, 640)
    expected = np.zeros((480, 640), bool)
    expected[45:471, 41:601] = True
    assert np.array_equal(m, expected)
    m2 = eigen_mask(960, 1280)
    expected2 = np.zeros((960, 1280), bool)
    expected2[90:942, 82:1202] = True
    assert np.array_equal(m2, expected2)
    half = eigen_mask(240, 320)
    assert half.shape == (240, 320)
    rows, cols = np.flatnonzero(half.any(1)), np.flatnonzero(half.any(0))
    assert half[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1].all()  # one rectangle
    assert half.sum() == len(rows) * len(cols)
    for got, want in ((rows[0], 45 / 2), (rows[-1] + 1, 471 / 2), (cols[0], 41 / 2),
                      (cols[-1] + 1, 601 / 2)):
        assert abs(got - want) <= 0.5


# --------------------------------------------------------------------------- 7/8. models


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """A 1-step student trained at 64 x 96 on a copy of the tiny store."""
    tmp = tmp_path_factory.mktemp("eval_student")
    store = tmp / "store"
    with FrameStoreWriter(store, make_meta()) as w:
        for i in range(4):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    cfg = compose("train", [f"data={store}", f"runs_root={tmp / 'runs'}",
                            "dataset.loader.num_workers=0", "dataset.size=[64,96]",
                            "dataset.loader.batch_size=2", "model=mobilenetv3_small",
                            "trainer.freeze_encoder_epochs=0", "trainer.progress=false",
                            "trainer.image_every_steps=null", "trainer.max_steps=1"])
    train(cfg)
    ckpt = tmp / "runs" / "default" / "main" / "checkpoints" / "best.pt"
    assert ckpt.is_file()
    return {"store": store, "ckpt": ckpt, "tmp": tmp}


@pytest.fixture(scope="module")
def checkpoint_result(student):
    predictor = CheckpointPredictor(student["ckpt"])
    ds, paths = eval_dataset({"path": str(student["store"])}, "val", predictor.input_size)
    return predictor, evaluate(predictor, ds, EvalConfig(), progress=False), paths


def test_checkpoint_predictor_and_cli(student, checkpoint_result, tmp_path, capsys):
    predictor, r, paths = checkpoint_result
    assert predictor.input_size == (64, 96)
    assert predictor.describe()["kind"] == "checkpoint" and predictor.describe()["step"] == 1
    assert paths == [str(student["store"])]
    assert r["frames"] == 2 and r["depth"]["images"] == 2
    assert all(math.isfinite(r["depth"][k]) for k in DEPTH_KEYS)
    assert r["seg"] is not None and 0 <= r["seg"]["miou"] <= 1  # logits from the seg head
    assert r["_worst_images"][0]["pred"].shape == (64, 96)
    out = tmp_path / "out"
    assert main(["eval", f"checkpoint={student['ckpt']}", f"data={student['store']}",
                 "split=val", f"out={out}", "progress=false"]) == 0
    assert "metrics.json" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) == STABLE_KEYS
    assert m["source"]["kind"] == "checkpoint" and m["source"]["path"] == str(student["ckpt"])
    assert m["data"] == {"paths": [str(student["store"])], "split": "val"}
    assert m["frames"] == 2 and m["truth"] == {"gt": 2, "tof": 0, "none": 0}
    assert set(m["bands"]) == {"0.3-1.0"} and set(m["config"]) >= {"alignment", "bands"}
    for k in DEPTH_KEYS:
        assert m["depth"][k] == pytest.approx(r["depth"][k], rel=1e-5), k
    assert [w["id"] for w in m["worst"]] == [w["id"] for w in r["worst"]]
    assert (out / "metrics.md").read_text().startswith("# ")
    assert list((out / "tb").glob("events.out.tfevents.*"))
    img = cv2.imread(str(out / "worst_frames.png"))
    # column headers, one captioned row (the two val frames are neighbours: one example),
    # colour bars
    assert img is not None and img.shape[0] == 22 + (18 + 64) + 30 and img.shape[1] == 4 * 96


def test_the_worst_frames_are_not_neighbours():
    from distill.eval.evaluate import WORST_MIN_GAP, _keep_worst

    worst = []
    for i, rmse in [(10, 0.5), (11, 0.6), (12, 0.4), (40, 0.3), (41, 0.2), (90, 0.1)]:
        worst = _keep_worst(worst, {"id": f"a/{i:06d}", "rmse": rmse}, 3)
    assert [w["id"] for w in worst] == ["a/000011", "a/000040", "a/000090"]
    worst = _keep_worst(worst, {"id": "b/000011", "rmse": 0.35}, 3)   # another sequence
    assert [w["id"] for w in worst] == ["a/000011", "b/000011", "a/000040"]
    assert WORST_MIN_GAP > 1


class _Wrap(torch.nn.Module):
    """The student as a (depth, seg_logits) tuple; ``unit_input``: the model takes RGB in
    [0, 1] and applies the ImageNet normalisation itself."""

    def __init__(self, model, unit_input=False):
        super().__init__()
        self.model = model
        self.unit_input = unit_input
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))

    def forward(self, x):
        if self.unit_input:
            x = (x - self.mean) / self.std
        out = self.model(x)
        return out.depth, out.seg_logits


def _export(model, folder, mean, std):
    folder.mkdir()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(model.eval(), (torch.zeros(1, 3, 64, 96),), str(folder / "model.onnx"),
                          input_names=["image"], output_names=["depth", "seg_logits"],
                          opset_version=17, dynamo=False,
                          dynamic_axes={"image": {0: "batch"}, "depth": {0: "batch"},
                                        "seg_logits": {0: "batch"}})
    (folder / "manifest.json").write_text(json.dumps({
        "input": {"size": [64, 96], "mean": list(mean), "std": list(std)},
        "outputs": {"depth": {"kind": "metric_depth"}}}))
    return folder


@pytest.fixture(scope="module")
def bundle(student):
    predictor = CheckpointPredictor(student["ckpt"])
    return _export(_Wrap(predictor.student), student["tmp"] / "bundle", IMAGENET_MEAN,
                   IMAGENET_STD)


def test_onnx_bundle_matches_the_checkpoint(student, checkpoint_result, bundle, tmp_path):
    _, ref, _ = checkpoint_result
    predictor = OnnxPredictor(bundle)
    assert predictor.input_size == (64, 96)
    ds, _ = eval_dataset({"path": str(student["store"])}, "val", predictor.input_size)
    r = evaluate(predictor, ds, EvalConfig(), progress=False)
    for k in DEPTH_KEYS:
        assert r["depth"][k] == pytest.approx(ref["depth"][k], rel=1e-3), k
    assert r["seg"]["miou"] == pytest.approx(ref["seg"]["miou"], abs=1e-6)
    out = tmp_path / "out"
    assert main(["eval", f"bundle={bundle}", f"data={student['store']}", f"out={out}",
                 "progress=false"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["source"]["kind"] == "onnx" and m["depth"]["rmse"] == pytest.approx(
        ref["depth"]["rmse"], rel=1e-3)
    bare = OnnxPredictor(bundle / "model.onnx")  # no manifest: the size from the graph
    assert bare.input_size == (64, 96)


def test_onnx_bundle_with_its_own_normalisation(student, checkpoint_result, tmp_path):
    """A bundle whose manifest asks for [0, 1] RGB gets it (not ImageNet-normalised input)."""
    _, ref, _ = checkpoint_result
    folder = _export(_Wrap(CheckpointPredictor(student["ckpt"]).student, unit_input=True),
                     tmp_path / "unit", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    predictor = OnnxPredictor(folder)
    ds, _ = eval_dataset({"path": str(student["store"])}, "val", predictor.input_size)
    r = evaluate(predictor, ds, EvalConfig(), progress=False)
    for k in ("abs_rel", "rmse", "mae", "delta1"):
        assert r["depth"][k] == pytest.approx(ref["depth"][k], rel=1e-3), k


def test_onnx_bundle_errors(bundle, tmp_path):
    with pytest.raises(ConfigError, match="model file is missing"):
        OnnxPredictor(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "model.onnx").write_bytes((bundle / "model.onnx").read_bytes())
    (broken / "manifest.json").write_text("{nope")
    with pytest.raises(ConfigError, match="not valid JSON"):
        OnnxPredictor(broken)
    (broken / "manifest.json").write_text(json.dumps(
        {"outputs": {"depth": {"kind": "relative_depth"}}}))
    with pytest.raises(ConfigError, match="relative_depth"):
        OnnxPredictor(broken)


# --------------------------------------------------------------------------- 9. teacher


def test_teacher_on_the_tiny_store(tiny_store, tmp_path):
    out = tmp_path / "out"
    assert main(["eval", "teacher_labels=true", f"data={tiny_store}", "split=null", f"out={out}",
                 "progress=false", "dataset.size=null"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["source"]["kind"] == "teacher" and m["source"]["unaligned_frames"] == 0
    assert m["frames"] == 4 and m["depth"]["images"] == 4
    assert all(math.isfinite(m["depth"][k]) for k in DEPTH_KEYS)
    # teacher = ToF / 2 aligned back to metres; the truth is ToF + 1 cm
    assert m["depth"]["mae"] < 0.03 and m["depth"]["delta1"] > 0.99


def test_teacher_frames_that_fail_to_align_are_counted(tmp_path):
    frames = [frame_arrays(i) for i in range(3)]
    frames[1]["conf"] = np.zeros((H, W), np.float32)  # no valid ToF: alignment fails
    store = tmp_path / "store"
    with FrameStoreWriter(store, make_meta()) as w:
        for i, a in enumerate(frames):
            w.write("seq", i, i * 33_000_000, None, **a)
    predictor = TeacherPredictor()
    r = evaluate(predictor, FrameDataset(store, split=None, size=None), EvalConfig(),
                 batch_size=2, progress=False)
    assert predictor.describe()["unaligned_frames"] == 1
    assert r["depth"]["images"] == 2 and r["depth"]["skipped"] == 1
    assert all(math.isfinite(r["depth"][k]) for k in DEPTH_KEYS)


# --------------------------------------------------------------------------- 10. errors


def test_build_predictor_needs_exactly_one_source(tmp_path):
    with pytest.raises(ConfigError,
                       match="checkpoint=, bundle=, predictions=, teacher_labels=true") as e:
        build_predictor()
    assert "none" in str(e.value)
    with pytest.raises(ConfigError, match="exactly one") as e:
        build_predictor(predictions=str(tmp_path), teacher=True)
    assert "predictions" in str(e.value) and "teacher" in str(e.value)
    assert isinstance(build_predictor(predictions=str(tmp_path)), SavedPredictor)
    assert isinstance(build_predictor(teacher=True), TeacherPredictor)


def test_bad_eval_config_raises():
    with pytest.raises(ConfigError, match="metrics.alignment"):
        EvalConfig(alignment="mean")
    with pytest.raises(ConfigError, match="metrics.truth"):
        EvalConfig(truth="lidar")
    with pytest.raises(ConfigError, match="metrics.bands"):
        EvalConfig(bands=[[1.0, 0.5]])
    with pytest.raises(ConfigError, match="min_depth < max_depth"):
        EvalConfig(min_depth=5.0, max_depth=1.0)


def test_cli_errors_exit_2(tiny_store, tmp_path, capsys):
    missing = tmp_path / "nothing"
    assert main(["eval", f"predictions={missing}", f"data={tiny_store}", "progress=false",
                 f"out={tmp_path / 'out'}"]) == 2
    assert "folder is missing" in capsys.readouterr().err
    preds = write_predictions(tmp_path / "preds", {})
    assert main(["eval", f"predictions={preds}", f"data={tiny_store}", "progress=false",
                 "metrics.alignment=mean", f"out={tmp_path / 'out'}"]) == 2
    assert "metrics.alignment" in capsys.readouterr().err
    assert main(["eval", f"data={tiny_store}", "progress=false"]) == 2
    assert "exactly one of" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_bad_prediction_file_names_it(tmp_path):
    store = write_store(tmp_path / "store", [{"gt": full(1.0)}])
    preds = write_predictions(tmp_path / "preds", {0: np.ones((2, H, W))})
    with pytest.raises(ConfigError, match="000000.npy"):
        run_saved(store, preds)


def test_eval_reads_the_dataset_keys_it_composes():
    """eval.yaml composes dataset/default.yaml: its loader and split keys work (the top-level
    batch_size, num_workers and split are shortcuts for them), none is composed and ignored."""
    cfg = compose("eval", ["dataset.loader.batch_size=4", "dataset.loader.num_workers=1",
                           "dataset.split=train"])
    assert (cfg.batch_size, cfg.num_workers, cfg.split) == (4, 1, "train")
    cfg = compose("eval", ["batch_size=3", "split=null"])
    assert cfg.batch_size == 3 and cfg.split is None
    assert compose("eval", []).split == "val"


@pytest.mark.parametrize("workers", [0, 1])
def test_skipped_bad_frames_are_counted_and_shown(tmp_path, capsys, workers):
    """dataset.on_error=skip replaces a corrupt frame by the next good one; the count
    reaches metrics.json and the table also when loader workers read the frames."""
    store = tmp_path / "s"
    with FrameStoreWriter(store, make_meta()) as w:
        for i in range(4):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    bad = store / "seq" / "rgb" / "000003.png"   # in the val split (seq[2:])
    bad.write_bytes(bad.read_bytes()[:20])
    out = tmp_path / "o"
    assert main(["eval", "teacher_labels=true", f"data={store}", "dataset.on_error=skip",
                 f"num_workers={workers}", f"out={out}", "progress=false"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["bad_frames_skipped"] == 1
    assert "1 bad frames skipped" in capsys.readouterr().out


def test_regions_are_given_as_a_mapping_on_the_command_line():
    """The documented ``metrics.regions={floor: [...]}`` adds keys to an empty mapping,
    which Hydra alone refuses without ``++``."""
    cfg = compose("eval", ["metrics.regions={floor:[0.3,2.5],tof_holes:[0.3,2.5]}"])
    assert dict(cfg.metrics.regions) == {"floor": [0.3, 2.5], "tof_holes": [0.3, 2.5]}
    with pytest.raises(ConfigError, match="unknown key metrics.regionz"):
        compose("eval", ["metrics.regionz={floor:[0.3,2.5]}"])
