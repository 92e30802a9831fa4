"""Runtime inference backends: a bundle's manifest and a foreign model's YAML."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml

from distill.runtime.backend import OnnxBackend, build_backend, read_spec


class TwoHeads(torch.nn.Module):
    def forward(self, x):
        depth = x.mean(1, keepdim=True).abs() + 1.0
        seg = torch.cat([x[:, :1], -x[:, :1], x[:, 1:2], x[:, 2:3], x[:, :1] * 0,
                         x[:, :1] * 0 - 5], 1)
        return depth, seg


@pytest.fixture
def bundle(tmp_path):
    b = tmp_path / "bundle"
    b.mkdir()
    torch.onnx.export(TwoHeads(), (torch.zeros(1, 3, 8, 12),), str(b / "model.onnx"),
                      input_names=["image"], output_names=["depth", "seg_logits"],
                      opset_version=17, dynamo=False)
    (b / "manifest.json").write_text(json.dumps({
        "input": {"size": [8, 12], "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]},
        "outputs": {"depth": {"kind": "metric_depth"}}}))
    return b


def test_bundle_backend_configures_itself_from_the_manifest(bundle):
    be = build_backend("onnx", str(bundle))
    assert be.spec.input.size == (8, 12) and be.spec.kind == "metric_depth"
    rgb = np.full((16, 24, 3), 255, np.uint8)        # resized to the model's 8 x 12
    out = be.infer(rgb)
    assert out.depth.shape == (8, 12) and out.kind == "metric_depth"
    np.testing.assert_allclose(out.depth, 2.0, rtol=1e-6)   # mean of ones (0..1 scale) + 1
    assert out.labels.shape == (8, 12) and (out.labels == 0).all()
    assert out.seconds > 0


def test_foreign_model_yaml(bundle, tmp_path):
    spec = tmp_path / "da3.yaml"
    spec.write_text(yaml.safe_dump({"model": str(bundle / "model.onnx"),
                                    "input": {"size": [8, 12]},
                                    "output": {"name": "depth", "kind": "relative_disparity"}}))
    be = OnnxBackend(spec)
    assert be.spec.kind == "relative_disparity" and be.seg_name is None
    assert be.infer(np.zeros((8, 12, 3), np.uint8)).labels is None
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"model": "x.onnx", "input": {"size": [8, 12]},
                                   "output": {"kind": "depthish"}}))
    with pytest.raises(ValueError, match="output.kind"):
        read_spec(bad)
    with pytest.raises(ValueError, match="no manifest.json"):
        read_spec(tmp_path)
    assert build_backend("none") is None
    with pytest.raises(ValueError, match="backend.kind=.*: one of onnx"):
        build_backend("magic", "x")


def test_a_relative_disparity_model_is_calibrated_in_disparity(bundle, tmp_path):
    from distill.runtime.pipeline import FusionPipeline, RuntimeFrame, named_config

    spec = tmp_path / "da3.yaml"
    spec.write_text(yaml.safe_dump({"model": str(bundle / "model.onnx"),
                                    "input": {"size": [8, 12]},
                                    "output": {"name": "depth", "kind": "relative_disparity"}}))
    pipe = FusionPipeline(named_config("D"), OnnxBackend(spec))
    cal = pipe.cfg.calibration
    assert cal.kind == "relative_disparity" and cal.smoothing == 1.0 and cal.gate_ratio is None
    # a white image: the model's "disparity" is 2 everywhere; the ToF sees 2 m on the left
    # half, so the holes on the right must be filled with 2 m (scale = median(tof * disp))
    tof = np.zeros((16, 24), np.float32)
    tof[:, :12] = 2.0
    K = np.array([[20.0, 0, 12], [0, 20.0, 8], [0, 0, 1]])
    res = pipe.step(RuntimeFrame(0.0, (0.0, 0.0, 0.0), K, np.eye(4),
                                 np.full((16, 24, 3), 255, np.uint8), tof,
                                 np.ones((16, 24), np.float32)))
    np.testing.assert_allclose(res.fused[:, 12:], 2.0, rtol=1e-5)
