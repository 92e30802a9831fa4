"""Conformance with transformers itself: a Depth Anything folder saved by its own
``save_pretrained`` (model and ``DPTImageProcessor``), run by our HF teacher and by
transformers' own processor, model and ``post_process_depth_estimation``."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import tiny_depth_anything

from distill.config import ConfigError
from distill.teachers.base import TeacherInput, preprocess
from distill.teachers.hf_teacher import HFTeacher

transformers = pytest.importorskip("transformers")


def saved_depth_anything(folder, **processor):
    """A tiny Depth Anything and its DPTImageProcessor, saved by transformers itself."""
    model = tiny_depth_anything(56)
    model.save_pretrained(str(folder))
    transformers.DPTImageProcessor(**processor).save_pretrained(str(folder))
    return model


def test_depth_equals_transformers_own_pipeline(tmp_path):
    # Depth Anything's processor settings at a small size: 56 with the aspect kept, x14
    folder = tmp_path / "da"
    model = saved_depth_anything(folder, size={"height": 56, "width": 56},
                                keep_aspect_ratio=True, ensure_multiple_of=14, resample=3,
                                image_mean=[0.485, 0.456, 0.406],
                                image_std=[0.229, 0.224, 0.225])
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (2, 48, 64, 3), dtype=np.uint8)
    proc = transformers.AutoImageProcessor.from_pretrained(str(folder))
    inputs = proc(images=list(rgb), return_tensors="pt")
    with torch.no_grad():
        out = model(**inputs)
    theirs = np.stack([r["predicted_depth"].numpy() for r in proc.post_process_depth_estimation(
        out, target_sizes=[(48, 64)] * 2)])
    teacher = HFTeacher(folder, "relative_disparity")
    assert teacher.spec.backend == "transformers" and teacher.spec.keep_aspect_ratio
    x = preprocess(rgb, teacher.spec)
    assert x.shape == tuple(inputs["pixel_values"].shape) == (2, 3, 42, 56)
    np.testing.assert_allclose(x, inputs["pixel_values"].numpy(), rtol=0, atol=1e-6)
    ours = teacher.predict(rgb)
    assert ours.shape == theirs.shape == (2, 48, 64)
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-6)


def test_the_518_processor_gives_transformers_size_for_a_vga_quarter_frame(tmp_path):
    # DA-V2's processor: 518 x 518, keep_aspect_ratio, multiples of 14. transformers gives
    # 392 x 518 for a 240 x 320 frame; an exact 518 x 518 stretches it
    proc = transformers.DPTImageProcessor(size={"height": 518, "width": 518},
                                          keep_aspect_ratio=True, ensure_multiple_of=14,
                                          resample=3)
    proc.save_pretrained(str(tmp_path))
    rgb = np.random.default_rng(1).integers(0, 256, (1, 240, 320, 3), dtype=np.uint8)
    from distill.runtime.network_input import from_preprocessor as _from_preprocessor

    spec = _from_preprocessor(tmp_path, TeacherInput(), True)
    assert spec.network_size(240, 320) == (392, 518)
    theirs = proc(images=list(rgb), return_tensors="pt")["pixel_values"].numpy()
    np.testing.assert_allclose(preprocess(rgb, spec), theirs, rtol=0, atol=1e-6)
    # without the key the YAML's own behaviour stays: an exact size stretches
    assert TeacherInput(size=[518, 518], multiple_of=14).network_size(240, 320) == (518, 518)


def test_processors_and_settings_it_cannot_follow_are_named(tmp_path):
    (tmp_path / "preprocessor_config.json").write_text(
        '{"image_processor_type": "ZoeDepthImageProcessor"}')
    from distill.runtime.network_input import from_preprocessor as _from_preprocessor

    with pytest.raises(ConfigError, match="ZoeDepthImageProcessor"):
        _from_preprocessor(tmp_path, TeacherInput(), True)
    (tmp_path / "preprocessor_config.json").write_text('{"do_pad": true}')
    with pytest.raises(ConfigError, match="do_pad"):
        _from_preprocessor(tmp_path, TeacherInput(), True)
    with pytest.raises(ConfigError, match="area"):
        TeacherInput(interpolation="area", backend="transformers")


def _dynamic_channel_mean_onnx(path, h="h", w="w"):
    """An ONNX model with dynamic height and width, (1, 3, H, W) -> (1, H, W): the mean of
    the channels (a stand-in for a depth network whose export keeps its sizes open; fixed
    with integer ``h``, ``w``)."""
    import onnx
    from onnx import TensorProto, helper

    node = helper.make_node("ReduceMean", ["pixel_values", "axes"], ["predicted_depth"],
                            keepdims=0)
    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1])
    graph = helper.make_graph(
        [node], "mean", [helper.make_tensor_value_info("pixel_values", TensorProto.FLOAT,
                                                       [1, 3, h, w])],
        [helper.make_tensor_value_info("predicted_depth", TensorProto.FLOAT, [1, h, w])],
        [axes])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)]), path)


def test_the_runtime_runs_a_dynamic_export_with_the_processor_read_whole(tmp_path):
    from distill.core.errors import InputError
    from distill.runtime.backend import OnnxBackend

    # DA-V2's processor at a small size; a model YAML of three lines points at it
    proc = transformers.DPTImageProcessor(size={"height": 56, "width": 56},
                                          keep_aspect_ratio=True, ensure_multiple_of=14,
                                          resample=3)
    proc.save_pretrained(str(tmp_path))
    _dynamic_channel_mean_onnx(tmp_path / "da.onnx")
    (tmp_path / "da.yaml").write_text("model: da.onnx\ninput: {preprocessor: .}\n"
                                      "output: {kind: relative_disparity}\n")
    backend = OnnxBackend(tmp_path / "da.yaml")
    rng = np.random.default_rng(4)
    for h, w in ((48, 64), (60, 44)):
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        pixel_values = proc(images=[rgb], return_tensors="pt")["pixel_values"]
        np.testing.assert_allclose(backend.spec.input.prepare(rgb), pixel_values.numpy(),
                                   rtol=0, atol=1e-6)
        depth = pixel_values.mean(1)   # what the model computes, in transformers' hands
        out = transformers.modeling_outputs.DepthEstimatorOutput(predicted_depth=depth)
        theirs = proc.post_process_depth_estimation(out, target_sizes=[(h, w)])[0]
        ours = backend.infer(rgb).depth
        assert ours.shape == (h, w)
        np.testing.assert_allclose(ours, theirs["predicted_depth"].numpy(), rtol=1e-5,
                                   atol=1e-5)
    # keys it does not know, and a fixed-size export the preprocessing does not fit
    (tmp_path / "bad.yaml").write_text("model: da.onnx\ninput: {keep_aspect: true}\n")
    with pytest.raises(InputError, match="unknown keys"):
        OnnxBackend(tmp_path / "bad.yaml")
    _dynamic_channel_mean_onnx(tmp_path / "fixed.onnx", 56, 56)
    (tmp_path / "fixed.yaml").write_text("model: fixed.onnx\ninput: {preprocessor: .}\n")
    with pytest.raises(InputError, match="takes only 56x56"):
        OnnxBackend(tmp_path / "fixed.yaml").infer(rgb)
