"""The simulated detector and segmenter: misses rise with distance and occlusion, boxes
jitter around the truth, false positives arrive at their rate, masks are off by at most
their boundary error, and everything is a function of (seed, frame)."""

from __future__ import annotations

from types import SimpleNamespace as NS

import numpy as np
import pytest

from distill.core.classes import CLASS_ID
from distill.core.errors import InputError
from distill.data.synthetic.detector import SimDetectorConfig, SimulatedDetector
from distill.runtime.semantics import Semantics
from distill.runtime.trigger import EventTrigger

H, W = 120, 160
PERSON, WALL = CLASS_ID["person"], CLASS_ID["wall"]


def _view():
    """A wall, a near person (2 m, 40x50 px) and a far one (8 m, 8x12 px)."""
    obj = np.full((H, W), 0, np.int32)
    cls = np.full((H, W), WALL, np.uint8)
    depth = np.full((H, W), 9.0, np.float32)
    for o, (r0, r1, c0, c1, d) in enumerate([(30, 80, 20, 60, 2.0),
                                             (50, 62, 120, 128, 8.0)], start=1):
        obj[r0:r1, c0:c1], cls[r0:r1, c0:c1], depth[r0:r1, c0:c1] = o, PERSON, d
    return NS(primary=NS(obj=obj, cls=cls, depth=depth))


def _run(det, n=300):
    rgb = np.zeros((H, W, 3), np.uint8)
    out = []
    for i in range(n):
        det.feed(_view(), i)
        out.append(det.detect(rgb))
    return out


def test_misses_rise_with_distance_and_occlusion_and_walls_are_not_detected():
    cfg = SimDetectorConfig(false_positives=0.0, confusion=0.0)
    runs = _run(SimulatedDetector(cfg, seed=3))
    near = np.mean([any(b[0] < 80 for b in d.boxes) for d in runs])
    far = np.mean([any(b[0] > 100 for b in d.boxes) for d in runs])
    p_near = cfg.p_max * np.exp(-2.0 / cfg.miss_scale_m)             # 2000 px: no penalty
    p_far = cfg.p_max * np.exp(-8.0 / cfg.miss_scale_m) * 96 / cfg.min_pixels
    assert abs(near - p_near) < 0.07 and abs(far - p_far) < 0.07 and near > far + 0.3
    assert all((d.classes == PERSON).all() for d in runs)           # never the wall
    boxes = np.array([b for d in runs for b in d.boxes if b[0] < 80])
    np.testing.assert_allclose(boxes.mean(0), [20, 30, 60, 80], atol=1.0)   # unbiased
    assert 0.5 < boxes.std(0)[0] < 4.0                                # but jittered


def test_false_positives_arrive_at_their_rate_and_draws_repeat():
    cfg = SimDetectorConfig(false_positives=1.0, p_max=0.0)
    runs = _run(SimulatedDetector(cfg, seed=1))
    assert abs(np.mean([len(d) for d in runs]) - 1.0) < 0.15
    again = _run(SimulatedDetector(cfg, seed=1), 20)
    assert all(np.array_equal(a.boxes, b.boxes) for a, b in zip(runs[:20], again, strict=True))
    with pytest.raises(InputError, match="unknown classes"):
        SimDetectorConfig(classes=("dog",))


def test_masks_are_the_objects_within_their_boundary_error_and_drive_the_labels():
    cfg = SimDetectorConfig(false_positives=0.0, p_max=1.0, miss_scale_m=1e6, min_pixels=1,
                            mask_error_px=2, confusion=0.0)   # (a confused class is a new
                                                              # track: another event)
    sim = SimulatedDetector(cfg, seed=0)
    truth = _view().primary.obj == 1
    rgb = np.zeros((H, W, 3), np.uint8)
    sem = Semantics(sim, sim, EventTrigger())
    for i in range(4):
        sim.feed(_view(), i)
        step = sem.labels(rgb, (H, W), coverage=0.9)
    assert sim.calls == 1                      # the person is new once, then carried
    (m,) = sim.masks(rgb, np.array([[18, 28, 62, 82]]))
    diff = m ^ truth
    rows, cols = np.nonzero(diff)
    assert (np.minimum.reduce([abs(rows - 30), abs(rows - 79), abs(cols - 20),
                               abs(cols - 59)]) <= 2).all()   # only near the boundary
    assert (step.labels[40:70, 25:55] == PERSON).all()
