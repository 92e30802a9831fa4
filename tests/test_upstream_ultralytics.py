"""Conformance with ultralytics itself: a YOLOv8n exported by ultralytics' own exporter
(random weights, plain and nms=True), run by our OnnxDetector with its letterbox, its
metadata's class names and its layouts, against ultralytics' own predictor on the same
frame. ultralytics pulls the non-headless OpenCV, so it lives in its own environment
(``.venv-upstream``, built by ``make test``); the reference runs there
(tests/upstream/ultralytics_reference.py) and this test compares in ours."""

from __future__ import annotations

import ast
import json

import numpy as np
import onnx
import pytest
import yaml
from conftest import run_upstream

from distill.runtime.detector import OnnxDetector, box_iou


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = run_upstream("ultralytics_reference.py", tmp_path_factory.mktemp("ultralytics"))
    return out, json.loads((out / "reference.json").read_text())


@pytest.mark.parametrize("export, layout", [("yolov8n", "yolov8"), ("yolov8n_nms", "nms")])
def test_boxes_equal_ultralytics_own_predictor(reference, export, layout):
    out, ref = reference
    # every detector class to one of ours, so nothing is dropped; the names come from the
    # export's metadata (the YAML leaves 'classes' out)
    meta = {p.key: p.value for p in onnx.load(str(out / f"{export}.onnx")).metadata_props}
    names = list(ast.literal_eval(meta["names"]).values())
    spec = {"model": f"{export}.onnx", "input": {"size": [64, 64], "mean": [0, 0, 0],
                                                   "std": [1, 1, 1]},
            "resize": "letterbox", "layout": layout, "class_map": {n: "other" for n in names},
            "score_threshold": 0.25, "iou_threshold": 0.45, "max_detections": 100}
    (out / f"{export}.yaml").write_text(yaml.safe_dump(spec))
    det = OnnxDetector(out / f"{export}.yaml")
    assert det.spec.classes == names and len(names) == 80
    d = det.detect(np.load(out / "frame.npy"))
    theirs = np.asarray(ref[export]["boxes"], np.float32).reshape(-1, 4)
    assert len(theirs) > 10 and len(d) == len(theirs)
    iou = box_iou(theirs, d.boxes)
    best = iou.argmax(1)
    assert len(set(best.tolist())) == len(theirs)        # one of ours for each of theirs
    assert iou.max(1).min() >= 0.99
    np.testing.assert_allclose(d.scores[best], ref[export]["scores"], rtol=1e-4, atol=1e-5)
