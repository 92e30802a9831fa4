"""Teachers (ONNX, transformers, simulated) and `distill label`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import tiny_depth_anything

from distill.cli.main import main
from distill.config import ConfigError, compose
from distill.data.dataset import FrameDataset
from distill.data.framestore import Frame, FrameRef, FrameStore
from distill.teachers.base import TeacherInput, output_to_frame, preprocess
from distill.teachers.label import build_teacher, label
from distill.teachers.onnx_teacher import OnnxTeacher
from distill.teachers.sim_teacher import SimTeacher


class TinyDepth(torch.nn.Module):
    """Positive 'disparity' from a 3x3 convolution: a stand-in for a Depth Anything export."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.conv = torch.nn.Conv2d(3, 1, 3, padding=1)

    def forward(self, x):
        return torch.nn.functional.softplus(self.conv(x))[:, 0] + 0.1


@pytest.fixture
def tiny_onnx(tmp_path):
    path = tmp_path / "tiny_depth.onnx"
    torch.onnx.export(TinyDepth().eval(), (torch.randn(1, 3, 8, 8),), str(path),
                      input_names=["pixel_values"], output_names=["predicted_depth"],
                      dynamic_axes={"pixel_values": {0: "b", 2: "h", 3: "w"},
                                    "predicted_depth": {0: "b", 1: "h", 2: "w"}},
                      opset_version=17, dynamo=False)
    return path


def test_preprocess_follows_the_input_spec():
    rgb = np.full((2, 30, 40, 3), 255, np.uint8)
    spec = TeacherInput(short_side=28, multiple_of=14, mean=[0.5] * 3, std=[0.5] * 3)
    x = preprocess(rgb, spec)
    assert x.shape == (2, 3, 28, 42)  # 28 x 37.3 rounded to multiples of 14
    assert np.allclose(x, 1.0)
    assert preprocess(rgb, TeacherInput(size=[16, 24])).shape == (2, 3, 16, 24)
    with pytest.raises(ConfigError, match="interpolation"):
        TeacherInput(interpolation="lanczos9")


def test_onnx_teacher_labels_a_store_and_resumes(tiny_store, tiny_onnx):
    teacher = OnnxTeacher(tiny_onnx, "relative_disparity", TeacherInput(size=[8, 8]))
    # the store already holds another teacher's labels: they are never mixed
    with pytest.raises(ConfigError, match="overwrite=true"):
        label(tiny_store, teacher, progress=False)
    res = label(tiny_store, teacher, batch_size=3, overwrite=True, progress=False)
    assert (res["labelled"], res["kept"], res["frames"]) == (4, 0, 4)
    store = FrameStore(tiny_store)
    assert (store.meta.teacher_kind, store.meta.teacher_name) == ("relative_disparity",
                                                                   "tiny_depth")
    assert not (tiny_store / "label.json").exists()
    ref = store.frames()[1]
    fr = store.read(ref, ("rgb", "teacher"))
    expect = teacher.predict(fr.rgb[None], [fr])[0]
    assert fr.teacher.shape == fr.rgb.shape[:2]
    np.testing.assert_allclose(fr.teacher, expect, rtol=2e-3)
    # an interrupted run (a label missing, the marker left) is finished, not redone
    store.path(ref, "teacher").unlink()
    (tiny_store / "label.json").write_text(json.dumps({"kind": "relative_disparity",
                                                       "name": "tiny_depth"}))
    res = label(tiny_store, teacher, progress=False)
    assert (res["labelled"], res["kept"]) == (1, 3)
    # ... and a different teacher may not take over an interrupted run
    (tiny_store / "label.json").write_text(json.dumps({"kind": "metric_depth", "name": "x"}))
    with pytest.raises(ConfigError, match="interrupted"):
        label(tiny_store, teacher, progress=False)
    (tiny_store / "label.json").unlink()
    # the dataset reads the new labels as disparity (a random convolution does not fit the
    # ToF, so the alignment falls back; that it tried is what matters here)
    ds = FrameDataset(tiny_store, split="train")
    assert ds.teacher_kind == "relative_disparity"
    assert ds[0]["align_rule"] in ("lsq_disparity", "skip_teacher")
    assert sum(ds.report()["align"].values()) == 1


def test_label_command_with_an_onnx_teacher(tiny_store, tiny_onnx, capsys):
    rc = main(["label", "teacher=onnx", f"teacher.path={tiny_onnx}", "teacher.kind=metric_depth",
               "teacher.input.short_side=null", "teacher.input.multiple_of=1",
               f"store={tiny_store}", "overwrite=true", "progress=false"])
    assert rc == 0
    assert "4 frames labelled" in capsys.readouterr().out
    assert FrameStore(tiny_store).meta.teacher_kind == "metric_depth"
    assert main(["label", "teacher=onnx", f"teacher.path={tiny_onnx}.missing",
                 f"store={tiny_store}"]) == 2


def test_hf_teacher_from_a_local_folder(tiny_store, tmp_path):
    model = tiny_depth_anything(28)
    folder = tmp_path / "tiny-da"
    model.save_pretrained(str(folder))
    (folder / "preprocessor_config.json").write_text(json.dumps(
        {"image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5],
         "size": {"height": 28, "width": 28}, "ensure_multiple_of": 14}))
    teacher = build_teacher(compose("label", ["teacher=hf", f"teacher.path={folder}",
                                              "store=x"]).teacher)
    assert teacher.spec.size == [28, 28] and teacher.spec.mean == [0.5, 0.5, 0.5]
    res = label(tiny_store, teacher, overwrite=True, progress=False)
    assert res["labelled"] == 4
    fr = FrameStore(tiny_store).read(FrameStore(tiny_store).frames()[0], ("rgb", "teacher"))
    x = torch.from_numpy(preprocess(fr.rgb[None], teacher.spec))
    with torch.no_grad():
        direct = model(pixel_values=x).predicted_depth.numpy()
    expect = output_to_frame(direct, *fr.rgb.shape[:2], teacher.spec, "direct")[0]
    np.testing.assert_allclose(fr.teacher, expect, rtol=2e-3, atol=1e-4)
    with pytest.raises(ConfigError, match="config.json"):
        build_teacher({"type": "hf", "path": str(tmp_path), "kind": "relative_disparity"})


def test_sim_teacher_is_a_scaled_noisy_copy_of_the_truth(tiny_store):
    teacher = SimTeacher(seed=3)
    yy, xx = np.mgrid[0:48, 0:64].astype(np.float32)
    frames = [Frame(FrameRef("seq", i), 0, rgb=np.zeros((48, 64, 3), np.uint8),
                    gt=1.0 + 0.05 * yy + 0.01 * xx + 0.2 * i) for i in range(4)]
    a = teacher.predict(np.stack([f.rgb for f in frames]), frames)
    b = teacher.predict(np.stack([f.rgb for f in frames]), frames)
    np.testing.assert_array_equal(a, b)  # a pure function of (seed, sequence, index)
    for raw, fr in zip(a, frames, strict=True):
        ratio = raw / fr.gt
        assert np.std(np.log(ratio)) < 0.3  # one scale per frame, small smooth errors
    assert len({round(float(np.median(r / f.gt)), 4) for r, f in zip(a, frames, strict=True)}) > 1
    assert main(["label", "teacher=sim", f"store={tiny_store}", "overwrite=true",
                 "progress=false"]) == 0
    assert FrameStore(tiny_store).meta.teacher_name == "simulated_relative_depth"


def test_build_teacher_errors():
    with pytest.raises(ConfigError, match="teacher.type"):
        build_teacher({"type": "magic"})
    with pytest.raises(ConfigError, match="teacher.path"):
        build_teacher({"type": "onnx", "path": None, "kind": "relative_depth"})
    with pytest.raises(ConfigError, match="teacher kind"):
        build_teacher({"type": "onnx", "path": __file__, "kind": "depthish"})
