"""The ONNX detector: a tiny model with YOLO's real output signatures, decoding, NMS, the
class map, labels in the paper's priority, and one-line errors for bad models."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import yaml
from onnx import TensorProto, helper

from distill.core.classes import CLASS_ID, IGNORE_INDEX
from distill.core.errors import InputError
from distill.runtime.detector import Detections, OnnxDetector, boxes_to_labels, nms

CLASSES = ["person", "chair", "cup"]          # the detector's own names; cup is not mapped
CLASS_MAP = {"person": "person", "chair": "furniture"}


def _model(path, out: np.ndarray, size=(32, 32)) -> None:
    """An ONNX model whose output is ``out`` for any image (1, 3, H, W): a constant plus
    0 x the image's mean, so it runs the input through ONNX Runtime like a real one."""
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Constant", [], ["zero"], value=helper.make_tensor(
                 "z", TensorProto.FLOAT, [], [0.0])),
             helper.make_node("Mul", ["m", "zero"], ["m0"]),
             helper.make_node("Constant", [], ["det"], value=helper.make_tensor(
                 "d", TensorProto.FLOAT, out.shape, out.ravel().tolist())),
             helper.make_node("Add", ["det", "m0"], ["output0"])]
    graph = helper.make_graph(
        nodes, "tiny_yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, *size])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(out.shape))])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def _yaml(path, layout="yolov8", **extra) -> str:
    spec = {"model": "det.onnx", "input": {"size": [32, 32]}, "layout": layout,
            "classes": CLASSES, "class_map": CLASS_MAP, "score_threshold": 0.3,
            "iou_threshold": 0.5, **extra}
    path.write_text(yaml.safe_dump(spec))
    return str(path)


# five candidates in the model's 32x32 input: (cx, cy, w, h, class, score)
CANDIDATES = [(8, 8, 8, 8, 0, 0.9),      # a person
              (9, 8, 8, 8, 0, 0.8),      # the same person again: suppressed
              (24, 20, 10, 12, 1, 0.7),  # a chair
              (16, 28, 6, 4, 1, 0.2),    # a weak chair: below the threshold
              (20, 6, 6, 6, 2, 0.95)]    # a cup: not in the class map


def _v8() -> np.ndarray:
    out = np.zeros((1, 4 + len(CLASSES), len(CANDIDATES)), np.float32)
    for j, (cx, cy, w, h, k, s) in enumerate(CANDIDATES):
        out[0, :4, j] = (cx, cy, w, h)
        out[0, 4 + k, j] = s
    return out


def test_yolov8_layout_decodes_maps_and_suppresses(tmp_path):
    _model(tmp_path / "det.onnx", _v8())
    det = OnnxDetector(_yaml(tmp_path / "det.yaml"))
    rgb = np.zeros((48, 64, 3), np.uint8)        # the image is 2x wide, 1.5x tall
    d = det.detect(rgb)
    assert len(d) == 2 and d.seconds > 0
    assert d.classes.tolist() == [CLASS_ID["person"], CLASS_ID["furniture"]]
    np.testing.assert_allclose(d.scores, [0.9, 0.7], rtol=1e-6)
    np.testing.assert_allclose(d.boxes[0], [(8 - 4) * 2, (8 - 4) * 1.5, (8 + 4) * 2,
                                            (8 + 4) * 1.5], rtol=1e-6)


def test_yolov5_layout_multiplies_objectness(tmp_path):
    v8 = _v8()[0].T                                   # (N, 4 + C)
    obj = np.array([1.0, 1.0, 0.4, 1.0, 1.0], np.float32)[:, None]   # the chair: 0.7 x 0.4
    v5 = np.concatenate([v8[:, :4], obj, v8[:, 4:]], 1)[None]
    _model(tmp_path / "det.onnx", v5)
    d = OnnxDetector(_yaml(tmp_path / "det.yaml", layout="yolov5")).detect(
        np.zeros((32, 32, 3), np.uint8))
    assert d.classes.tolist() == [CLASS_ID["person"]]   # 0.28 < 0.3: the chair is dropped


def test_nms_keeps_the_best_of_overlapping_boxes():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30]], np.float32)
    assert nms(boxes, np.array([0.5, 0.9, 0.4]), 0.5).tolist() == [1, 2]
    assert nms(boxes, np.array([0.5, 0.9, 0.4]), 0.95).tolist() == [1, 0, 2]


def test_labels_follow_the_papers_priority_and_masks():
    dets = Detections(np.array([[0, 0, 8, 8], [4, 4, 12, 12]], np.float32),
                      np.array([0.9, 0.8], np.float32),
                      np.array([CLASS_ID["furniture"], CLASS_ID["person"]], np.uint8))
    lab = boxes_to_labels(dets, (8, 8), (16, 16))    # half the image's resolution
    assert lab[0, 0] == CLASS_ID["furniture"] and lab[3, 3] == CLASS_ID["person"]
    assert lab[2, 2] == CLASS_ID["person"]           # the overlap: person > furniture
    assert lab[7, 0] == IGNORE_INDEX
    person = np.zeros((16, 16), bool)
    person[10:12, 10:12] = True                      # the segmenter's mask of the person
    lab = boxes_to_labels(dets, (16, 16), masks=[np.ones((16, 16), bool), person])
    assert lab[5, 5] == CLASS_ID["furniture"] and lab[10, 10] == CLASS_ID["person"]


@pytest.mark.parametrize("change, message", [
    ({"layout": "ssd"}, "layout 'ssd': one of"),
    ({"class_map": {"person": "human"}}, "class_map values: unknown classes ['human']"),
    ({"class_map": {"sofa": "furniture"}}, "class_map names ['sofa'], which are not in"),
    ({"classes": ["person", "chair"]}, "expects (1, 4 + C, N) with 6 on axis 1"),
    ({"model": "nothere.onnx"}, "nothere.onnx: model file is missing"),
    ({"anchors": 3}, "unknown keys ['anchors']"),
])
def test_bad_models_are_one_line_errors(tmp_path, change, message):
    _model(tmp_path / "det.onnx", _v8())
    spec = yaml.safe_load(open(_yaml(tmp_path / "det.yaml")))
    spec.update(change)
    if change.get("classes"):
        spec["class_map"] = {"person": "person"}
    (tmp_path / "det.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(InputError) as e:
        OnnxDetector(tmp_path / "det.yaml")
    assert message in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(InputError, match="detector YAML not found"):
        OnnxDetector(tmp_path / "missing.yaml")


def test_letterbox_as_ultralytics_and_boxes_mapped_back_through_it(tmp_path):
    from distill.runtime.detector import letterbox, letterbox_params

    # a 48 x 64 frame into 32 x 32: r = 0.5, 24 x 32 resized, 4 rows of grey above and below
    (nh, nw), (gy, gx), pads = letterbox_params((48, 64), (32, 32))
    assert (nh, nw) == (24, 32) and (gy, gx) == (0.5, 0.5) and pads == (4, 4, 0, 0)
    # an odd split: 5 rows of padding go 2 above, 3 below (round(2.5 -+ 0.1))
    assert letterbox_params((54, 64), (32, 32))[2] == (2, 3, 0, 0)
    rgb = np.full((48, 64, 3), 200, np.uint8)
    img = letterbox(rgb, (32, 32))
    assert img.shape == (32, 32, 3) and (img[:4] == 114).all() and (img[-4:] == 114).all()
    assert (img[4:28] == 200).all()
    _model(tmp_path / "det.onnx", _v8())
    d = OnnxDetector(_yaml(tmp_path / "det.yaml", resize="letterbox")).detect(rgb)
    # the person at (8, 8) +- 4 in the canvas: minus 4 rows of padding, over the 0.5 gain
    np.testing.assert_allclose(d.boxes[0], [(8 - 4) / 0.5, (8 - 4 - 4) / 0.5,
                                            (8 + 4) / 0.5, (8 + 4 - 4) / 0.5], rtol=1e-6)


def test_an_nms_export_and_the_class_names_in_its_metadata(tmp_path):
    # ultralytics' nms=True export: (1, N, 6) x0, y0, x1, y1, score, class id (suppressed)
    out = np.zeros((1, 4, 6), np.float32)
    out[0, 0] = (4, 4, 12, 12, 0.9, 0)      # a person
    out[0, 1] = (20, 14, 28, 26, 0.7, 1)    # a chair
    out[0, 2] = (17, 3, 23, 9, 0.95, 2)     # a cup: not mapped
    out[0, 3] = (0, 0, 0, 0, 0.0, 0)        # padding rows score 0
    _model(tmp_path / "det.onnx", out)
    m = onnx.load(str(tmp_path / "det.onnx"))
    meta = m.metadata_props.add()           # as ultralytics writes it: str(dict)
    meta.key, meta.value = "names", str({i: n for i, n in enumerate(CLASSES)})
    onnx.save(m, str(tmp_path / "det.onnx"))
    spec = yaml.safe_load(open(_yaml(tmp_path / "det.yaml", layout="nms")))
    del spec["classes"]                      # from the export's metadata
    (tmp_path / "det.yaml").write_text(yaml.safe_dump(spec))
    det = OnnxDetector(tmp_path / "det.yaml")
    assert det.spec.classes == CLASSES
    d = det.detect(np.zeros((32, 32, 3), np.uint8))
    assert d.classes.tolist() == [CLASS_ID["person"], CLASS_ID["furniture"]]
    np.testing.assert_allclose(d.boxes, [[4, 4, 12, 12], [20, 14, 28, 26]])
    # the (1, 300, 6) export under a yolov8 YAML is refused with the layout to use
    spec["layout"] = "yolov8"
    (tmp_path / "det.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(InputError, match=r"\(1, 4 \+ C, N\)"):
        OnnxDetector(tmp_path / "det.yaml")
    # no classes and no metadata: named
    _model(tmp_path / "det.onnx", out)
    with pytest.raises(InputError, match="no 'names' in its metadata"):
        OnnxDetector(tmp_path / "det.yaml")
