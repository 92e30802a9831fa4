"""Conformance with segment-anything itself: a reduced SAM built from its own modules
(random weights), its encoder and its decoder exported as segment-anything's ONNX exporter
does (``SamOnnxModel``, ``orig_im_size``), run by our OnnxSegmenter against
segment-anything's own ``SamPredictor`` on the same frame and box. The reference runs in
the upstream environment (tests/upstream/sam_reference.py)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import run_upstream

from distill.runtime.segmenter import OnnxSegmenter


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return run_upstream("sam_reference.py", tmp_path_factory.mktemp("sam"))


def _mask(out, resize):
    (out / f"sam_{resize}.yaml").write_text(yaml.safe_dump(
        {"encoder": "encoder.onnx", "decoder": "decoder.onnx", "input": {"size": [256, 256]},
         "resize": resize}))
    seg = OnnxSegmenter(out / f"sam_{resize}.yaml")
    return seg.masks(np.load(out / "frame.npy"), np.load(out / "box.npy")[None])[0]


def _iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def test_masks_equal_segment_anythings_own_predictor(reference):
    ref = np.load(reference / "reference.npy")
    assert ref.shape == (96, 128) and 0.05 < ref.mean() < 0.95
    assert _iou(_mask(reference, "longest_side"), ref) >= 0.99
    # the old stretch to 256 x 256 moves the mask: it is what the YAML key fixes
    assert _iou(_mask(reference, "stretch"), ref) < 0.97
