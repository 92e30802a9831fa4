"""No silent zero (distill/eval/health.py): the reasons a replay names."""

from __future__ import annotations

from distill.eval.health import detector_health, learned_health


def test_a_lost_tof_and_a_gated_scale_are_named_by_their_counts():
    counts, line = learned_health("L+D", 10, 8,
                                  {"low_coverage": 6, "gated": 2, "failed_fits": 0}, {}, 1e-3)
    assert counts["frames_without_learned"] == 8 and counts["calibration_rejected"] == 8
    assert line.startswith("L+D: no learned pixels in 8 of 10 frames (6 frames with too few "
                           "valid ToF pixels")
    assert "2 frames whose scale jump was rejected" in line
    # most frames with learned pixels and a scale: nothing to say
    assert learned_health("L+D", 10, 0, {"fits": 10}, {}, 1e-3)[1] is None


def test_a_detector_that_never_detects_says_so():
    assert "detected nothing in 5 frames" in detector_health(
        {"kind": "detector", "detections": 0.0}, 5)
    assert detector_health({"kind": "detector", "detections": 0.4}, 5) is None
    assert detector_health(None, 5) is None
