"""The on-demand segmenter: a tiny ONNX encoder and prompt decoder with SAM's signatures,
the event rules on constructed sequences (an event runs the segmenter once, no event never),
and masks carried forward between events."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import yaml
from onnx import TensorProto, helper

from distill.core.classes import CLASS_ID, IGNORE_INDEX
from distill.core.errors import InputError
from distill.runtime.detector import Detections
from distill.runtime.segmenter import MaskCache, OnnxSegmenter
from distill.runtime.semantics import Semantics
from distill.runtime.trigger import EventTrigger, TriggerConfig

H, W, S = 48, 64, 32          # the image, and the encoder's input side
PERSON, FURNITURE = CLASS_ID["person"], CLASS_ID["furniture"]


def _const(name, value):
    return helper.make_node("Constant", [], [name], value=helper.make_tensor(
        name + "_v", TensorProto.FLOAT, value.shape, value.ravel().tolist()))


def _save(path, nodes, inputs, outputs):
    graph = helper.make_graph(nodes, path.stem, inputs, outputs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def _models(root, decoder_inputs=("image_embeddings", "point_coords", "point_labels",
                                  "mask_input", "has_mask_input", "orig_im_size")):
    """Encoder: image -> embeddings (its mean, broadcast). Decoder: SAM's inputs -> a mask
    whose logits are > 0 in the lower half of every box's image (0 x the inputs, so the
    graph reads them all)."""
    f = TensorProto.FLOAT
    _save(root / "enc.onnx",
          [helper.make_node("ReduceMean", ["image"], ["m"], keepdims=1),
           _const("ones", np.ones((1, 8, 4, 4), np.float32)),
           helper.make_node("Mul", ["ones", "m"], ["image_embeddings"])],
          [helper.make_tensor_value_info("image", f, [1, 3, S, S])],
          [helper.make_tensor_value_info("image_embeddings", f, [1, 8, 4, 4])])
    shapes = {"image_embeddings": [1, 8, 4, 4], "point_coords": [1, 2, 2],
              "point_labels": [1, 2], "mask_input": [1, 1, 16, 16], "has_mask_input": [1],
              "orig_im_size": [2]}
    mask = np.full((1, 1, H, W), -1.0, np.float32)
    mask[..., H // 2:, :] = 1.0
    nodes, prev = [_const("mask", mask)], "mask"
    for i, name in enumerate(decoder_inputs):
        nodes += [helper.make_node("ReduceSum", [name], [f"s{i}"], keepdims=0),
                  _const(f"z{i}", np.zeros((), np.float32)),
                  helper.make_node("Mul", [f"s{i}", f"z{i}"], [f"p{i}"]),
                  helper.make_node("Add", [prev, f"p{i}"], [f"a{i}"])]
        prev = f"a{i}"
    nodes += [helper.make_node("Identity", [prev], ["masks"]),
              _const("iou_predictions", np.ones((1, 1), np.float32))]
    _save(root / "dec.onnx", nodes,
          [helper.make_tensor_value_info(n, f, shapes[n]) for n in decoder_inputs],
          [helper.make_tensor_value_info("masks", f, [1, 1, H, W]),
           helper.make_tensor_value_info("iou_predictions", f, [1, 1])])
    (root / "sam.yaml").write_text(yaml.safe_dump(
        {"encoder": "enc.onnx", "decoder": "dec.onnx", "input": {"size": [S, S]}}))
    return root / "sam.yaml"


def _dets(*boxes):
    """Detections from (x0, y0, x1, y1, class) tuples."""
    b = np.array([x[:4] for x in boxes], np.float32).reshape(-1, 4)
    return Detections(b, np.full(len(b), 0.9, np.float32),
                      np.array([x[4] for x in boxes], np.uint8))


class Scripted:
    """A detector that returns a constructed sequence, frame by frame."""

    def __init__(self, frames):
        self.frames, self.i = frames, 0

    def detect(self, rgb):
        d = self.frames[min(self.i, len(self.frames) - 1)]
        self.i += 1
        return d


def test_the_segmenter_refines_a_box_into_its_mask(tmp_path):
    seg = OnnxSegmenter(_models(tmp_path))
    (m,) = seg.masks(np.zeros((H, W, 3), np.uint8), np.array([[10, 10, 30, 40]]))
    assert m.shape == (H, W) and m[H // 2:].all() and not m[:H // 2].any()
    assert seg.calls == 1


def test_a_decoder_without_sams_inputs_is_refused(tmp_path):
    path = _models(tmp_path, ("image_embeddings", "point_coords", "point_labels"))
    with pytest.raises(InputError, match=r"lacks the inputs \['mask_input'"):
        OnnxSegmenter(path)
    with pytest.raises(InputError, match="segmenter YAML not found"):
        OnnxSegmenter(tmp_path / "none.yaml")


def test_an_event_runs_the_segmenter_once_and_no_event_never(tmp_path):
    seg = OnnxSegmenter(_models(tmp_path))
    rgb = np.zeros((H, W, 3), np.uint8)
    # a person enters at frame 0 and walks right; nothing else happens
    walk = [_dets((10 + 2 * k, 4, 26 + 2 * k, 44, PERSON)) for k in range(6)]
    sem = Semantics(Scripted(walk), seg, EventTrigger(TriggerConfig(coverage_below=0.3)))
    steps = [sem.labels(rgb, (H, W), coverage=0.6) for _ in walk]
    # confirmed over two frames, the new person runs the segmenter at frame 1, once
    assert seg.calls == 1 and [bool(s.fired) for s in steps] == [False, True] + [False] * 4
    assert steps[1].fired == ["new person"] and steps[1].ms["segmenter"] > 0
    # between events the mask moves with the box: the lower half of the box, 10 px on
    last = steps[-1].labels
    assert (last[H // 2:44, 20:36] == PERSON).all() and (last[:H // 2] == IGNORE_INDEX).all()
    assert (last[:, :20] == IGNORE_INDEX).all()   # where the box was at the event
    # furniture only, good coverage: no event, no call
    seg2 = OnnxSegmenter(_models(tmp_path))
    chairs = [_dets((5, 5, 20, 20, FURNITURE))] * 5
    sem2 = Semantics(Scripted(chairs), seg2, EventTrigger(TriggerConfig(coverage_below=0.3)))
    for _ in chairs:
        assert sem2.labels(rgb, (H, W), coverage=0.7).fired == []
    assert seg2.calls == 0


def test_the_rules_fire_on_their_own_events():
    person = _dets((10, 4, 26, 44, PERSON))
    t = EventTrigger(TriggerConfig(coverage_below=0.3, refresh_every=4, min_gap=2))
    fired = [t.update(k, person, coverage=c) for k, c in enumerate(
        [0.6, 0.6, 0.2, 0.2, 0.6, 0.6, 0.6, 0.6, 0.6])]
    # frame 0: a new person; 2: the ToF coverage dips (3: within min_gap); 6: the refresh
    assert [k for k, f in enumerate(fired) if f] == [0, 2, 6]
    assert fired[2] == ["ToF coverage 0.20"] and fired[6] == ["refresh"]
    assert t.fired == 3 and t.frames == 9
    e = EventTrigger(TriggerConfig(coverage_below=None, entropy_above=0.8,
                                   new_track_classes=()))
    assert e.update(0, person, entropy=0.5) == [] and e.update(1, person, entropy=1.1)
    assert EventTrigger().update(0, Detections(), coverage=0.0) == []   # nothing to refine
    # a one-frame false positive (or class confusion) starts no track; two frames do
    chair = _dets((40, 5, 60, 20, FURNITURE))
    ghost = _dets((40, 5, 60, 20, FURNITURE), (5, 5, 15, 40, PERSON))
    t = EventTrigger(TriggerConfig(coverage_below=None))
    seq = [chair, ghost] + [chair] * 6 + [ghost, ghost]
    assert [k for k, d in enumerate(seq) if t.update(k, d)] == [9]
    now = EventTrigger(TriggerConfig(coverage_below=None, confirm_frames=1))
    assert now.update(0, chair) == [] and now.update(1, ghost) == ["new person"]
    with pytest.raises(InputError, match="unknown classes"):
        TriggerConfig(new_track_classes=("dog",))


def test_masks_are_carried_by_their_box_or_fall_back_to_it():
    cache = MaskCache()
    m = np.zeros((H, W), bool)
    m[20:30, 10:20] = True
    cache.store(_dets((8, 18, 22, 32, PERSON)), [m])
    moved, other = cache.carry(_dets((13, 18, 27, 32, PERSON), (40, 0, 60, 10, FURNITURE)),
                               (H, W))
    assert moved[20:30, 15:25].all() and moved.sum() == m.sum()
    assert other.all()   # no refined box of its own: the whole box


class Counting:
    """A segmenter that records the boxes of each call and returns their lower halves."""

    def __init__(self):
        self.calls: list[int] = []

    def masks(self, rgb, boxes):
        self.calls.append(len(boxes))
        out = []
        for x0, y0, x1, y1 in np.asarray(boxes, np.float32).reshape(-1, 4):
            m = np.zeros(rgb.shape[:2], bool)
            m[int((y0 + y1) / 2):int(y1), int(x0):int(x1)] = True
            out.append(m)
        return out


def test_an_event_refines_only_its_boxes_unless_it_is_about_the_whole_frame():
    """A second person entering refines that person's box only; the first keeps its
    carried mask. A ToF-coverage event, or refine="all", refines every box."""
    rgb = np.zeros((H, W, 3), np.uint8)
    a = (4, 4, 20, 44, PERSON)
    b = (40, 4, 56, 44, PERSON)
    seq = [_dets(a), _dets(a), _dets(a), _dets(a, b), _dets(a, b), _dets(a, b)]
    seg = Counting()
    sem = Semantics(Scripted(seq), seg, EventTrigger(TriggerConfig(coverage_below=0.3)))
    steps = [sem.labels(rgb, (H, W), coverage=c) for c in (0.6, 0.6, 0.6, 0.6, 0.6, 0.1)]
    # frame 1: a confirmed (one box); frame 4: b confirmed (b only); frame 5: coverage (both)
    assert seg.calls == [1, 1, 2] and [s.refined for s in steps] == [0, 1, 0, 0, 1, 2]
    assert sem.boxes_refined == 4
    # a's carried mask is still its lower half at frame 4
    assert (steps[4].labels[:20, 4:20] == IGNORE_INDEX).all()
    assert (steps[4].labels[26:44, 4:20] == PERSON).all()
    seg_all = Counting()
    sem = Semantics(Scripted(seq), seg_all, EventTrigger(TriggerConfig(coverage_below=0.3)),
                    refine="all")
    for c in (0.6, 0.6, 0.6, 0.6, 0.6, 0.1):
        sem.labels(rgb, (H, W), coverage=c)
    assert seg_all.calls == [1, 2, 2]
    with pytest.raises(InputError, match="refine_boxes=some: one of"):
        Semantics(Scripted(seq), seg_all, refine="some")


def test_a_carried_mask_grows_with_its_box():
    """A person coming closer: the box doubles and the mask doubles with it, mapped from
    the box it was refined in (a frame-by-frame chain of boxes resamples nothing twice)."""
    cache = MaskCache()
    m = np.zeros((H, W), bool)
    m[14:24, 10:20] = True                        # the lower half of its box
    cache.store(_dets((10, 4, 20, 24, PERSON)), [m])
    (mid,) = cache.carry(_dets((10, 4, 25, 34, PERSON)), (H, W))
    (big,) = cache.carry(_dets((10, 4, 30, 44, PERSON)), (H, W))
    assert mid[19:34, 10:25].all() and mid.sum() == 15 * 15
    assert big[24:44, 10:30].all() and big.sum() == 20 * 20 and not big[:24].any()
    assert cache.missed == []


def test_sams_longest_side_resize_pads_and_scales_the_prompts_as_segment_anything():
    from distill.runtime.backend import InputSpec
    from distill.runtime.segmenter import SegmenterSpec, longest_side_shape, prepare

    assert longest_side_shape(480, 640, 1024) == (768, 1024)   # get_preprocess_shape
    assert longest_side_shape(240, 321, 1024) == (766, 1024)   # int(765.6 + 0.5)
    spec = SegmenterSpec(None, None, InputSpec((S, S)), "test", "longest_side")
    rgb = np.full((H, W, 3), 128, np.uint8)
    x, scale = prepare(rgb, spec)
    # 48 x 64 -> 24 x 32, zero-padded below after normalising; the prompts scaled alike
    assert x.shape == (1, 3, S, S) and (x[0, :, 24:] == 0).all() and (x[0, :, :24] != 0).all()
    np.testing.assert_allclose(scale, [0.5, 0.5])
    stretched, s2 = prepare(rgb, SegmenterSpec(None, None, InputSpec((S, S)), "test"))
    np.testing.assert_allclose(s2, [S / W, S / H])   # the default without the key
    assert (stretched != 0).all()


def test_an_unknown_resize_is_named(tmp_path):
    y = _models(tmp_path)
    spec = yaml.safe_load(open(y))
    spec["resize"] = "pad"
    y.write_text(yaml.safe_dump(spec))
    with pytest.raises(InputError, match="resize 'pad'"):
        OnnxSegmenter(y)


def test_low_resolution_masks_come_back_through_the_resize_that_made_the_input():
    from distill.runtime.backend import InputSpec
    from distill.runtime.segmenter import SegmenterSpec, mask_to_frame

    # a 16 x 16 mask of a 32 x 32 input; a 48 x 64 frame fills its top 24 x 32 (SAM's pad)
    logits = np.full((16, 16), -4.0, np.float32)
    logits[6:, :] = 4.0                    # the frame's lower half, and all of the padding
    sam = SegmenterSpec(None, None, InputSpec((S, S)), "test", "longest_side")
    m = mask_to_frame(logits, H, W, sam)
    assert m.shape == (H, W) and m[H // 2 + 1:].all() and not m[:H // 2 - 1].any()
    # SAM 2 stretches, so the same logits cover the frame from 6 / 16 of its height down
    m2 = mask_to_frame(logits, H, W, SegmenterSpec(None, None, InputSpec((S, S)), "t", "sam2"))
    assert m2[19:].all() and not m2[:17].any()
    # a mask already at the frame's size is only thresholded
    assert (mask_to_frame(np.where(m, 1.0, -1.0), H, W, sam) == m).all()


def test_sam2s_resize_is_the_float_image_stretched_bilinearly():
    from distill.runtime.backend import InputSpec
    from distill.runtime.segmenter import SegmenterSpec, prepare

    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, W // 2:] = 255
    x, scale = prepare(rgb, SegmenterSpec(None, None, InputSpec((96, 96), (0.0,) * 3,
                                                                 (1.0,) * 3), "t", "sam2"))
    np.testing.assert_allclose(scale, [96 / W, 96 / H])
    # the edge between the halves is interpolated in floats: 42.5 / 255 where a uint8 resize
    # would round to a whole step
    row = x[0, 0, 10]
    assert row[0] == 0 and row[-1] == 1 and np.isclose(row[47] * 255, 42.5)


def test_the_run_uses_a_segmenter_yaml_it_is_given_and_never_ignores_one(tmp_path):
    from distill.eval.replay import build_semantics

    yaml_path = str(_models(tmp_path))
    sem = build_semantics({"kind": "sim", "refine": True, "segmenter": yaml_path}, 0)
    assert isinstance(sem.segmenter, OnnxSegmenter)   # the simulated boxes, refined by it
    plain = build_semantics({"kind": "sim", "refine": True}, 0)
    assert plain.segmenter is plain.detector              # the simulated masks
    with pytest.raises(InputError, match="refines only with semantics.refine=true"):
        build_semantics({"kind": "sim", "segmenter": yaml_path}, 0)
    with pytest.raises(InputError, match="needs semantics.kind=onnx"):
        build_semantics({"kind": "sim", "detector": "yolov8n.yaml"}, 0)
