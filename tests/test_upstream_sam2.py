"""Conformance with SAM 2 itself: a reduced SAM 2 built from the sam2 package's own SAM 2.1
config (random weights), exported by benchmarks/export_sam2.py in the two-file signature
SAM 2's ONNX exporters share (``image_embed`` and the two high-resolution feature maps, no
``orig_im_size``, three low-resolution masks), run by our OnnxSegmenter against sam2's own
``SAM2ImagePredictor`` on the same frame and box. The reference runs in the upstream
environment (tests/upstream/sam2_reference.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml
from conftest import run_upstream

from distill.runtime.segmenter import OnnxSegmenter, prepare


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = run_upstream("sam2_reference.py", tmp_path_factory.mktemp("sam2"))
    assert yaml.safe_load((out / "sam2.yaml").read_text()) == {   # export_sam2.py's YAML
        "encoder": "encoder.onnx", "decoder": "decoder.onnx",
        "input": {"size": [1024, 1024]}, "resize": "sam2"}
    return out


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_masks_and_scores_equal_sam2s_own_predictor(reference):
    ref, scores = np.load(reference / "reference.npy"), np.load(reference / "scores.npy")
    rgb, box = np.load(reference / "frame.npy"), np.load(reference / "box.npy")[None]
    assert ref.shape == (96, 128) and 0.05 < ref.mean() < 0.95
    seg = OnnxSegmenter(reference / "sam2.yaml")
    assert seg.feature_names == ["high_res_feats_0", "high_res_feats_1", "image_embed"]
    (mask,) = seg.masks(rgb, box)
    assert _iou(mask, ref) >= 0.99
    # the predicted IoU of the mask kept is the predictor's best: the box reached the
    # decoder where SAM 2's transform_boxes puts it
    np.testing.assert_allclose(seg.last_scores, [scores.max()], atol=1e-4)


def test_the_old_reading_of_the_decoder_misses_sam2s_mask(reference):
    """What the segmenter did before it read SAM 2's signature: the first of the three
    masks, thresholded and resized by nearest neighbour."""
    ref = np.load(reference / "reference.npy")
    rgb, box = np.load(reference / "frame.npy"), np.load(reference / "box.npy")
    seg = OnnxSegmenter(reference / "sam2.yaml")
    image, scale = prepare(rgb, seg.spec)
    feed = dict(zip(seg.feature_names, seg.encoder.run(None, {"image": image}), strict=True))
    feed.update(point_coords=(box.reshape(2, 2) * scale)[None],
                point_labels=np.array([[2, 3]], np.float32),
                mask_input=np.zeros((1, 1, 256, 256), np.float32),
                has_mask_input=np.zeros(1, np.float32))
    (masks,) = seg.decoder.run(["masks"], feed)
    first = cv2.resize((masks[0, 0] > 0).astype(np.uint8), (128, 96),
                       interpolation=cv2.INTER_NEAREST) > 0
    assert _iou(first, ref) < 0.97
