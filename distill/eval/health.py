"""No silent zero: what a replay says when learned depth, or a detector, gives nothing.

A configuration that uses learned depth but fuses no learned pixel in most frames, or whose
scale calibration rejects most frames, gets one line that names the reason, counted from
the calibrator's and the pipeline's own counts:

* ``below_eps``: the model's output is at or below ``calibration.eps`` on every valid ToF
  pixel (a model in other units, or one that outputs nothing);
* ``no_valid_tof``: the ToF gave no valid pixel, or too few to fit (``min_coverage``);
* ``scale_lost`` / ``gated``: the scale was lost after its hold, or its jumps were rejected
  as outliers (``calibration.gate_ratio``);
* ``failed_fits``: a fit failed for another reason.

A detector that detects nothing in any frame gets its line too. The lines go to the log and
into ``metrics.json`` (``warnings``; per configuration ``learned_health``); ``distill sim``
does the same per row over its episodes (``sim.json``).
"""

from __future__ import annotations

from typing import Any

MOST = 0.5   # "most frames": more than this share


def learned_health(config: str, frames: int, empty: int, scale_counts: dict[str, int],
                   pipe_counts: dict[str, int], eps: float) -> tuple[dict[str, Any], str | None]:
    """(counts, a warning line or None) for configuration ``config``: its ``frames``, the
    ``empty`` ones without a learned pixel, the calibrator's counts
    (``ScaleCalibrator.counts``) and the pipeline's."""
    reasons = {
        "below_eps": int(scale_counts.get("below_eps", 0)),
        "no_valid_tof": int(scale_counts.get("low_coverage", 0)),
        "scale_lost": int(scale_counts.get("lost", 0)),
        "gated": int(scale_counts.get("gated", 0)),
        "failed_fits": int(scale_counts.get("failed_fits", 0))
        - int(scale_counts.get("below_eps", 0)),
    }
    rejected = reasons["no_valid_tof"] + reasons["gated"] + reasons["failed_fits"] \
        + reasons["below_eps"]
    counts = {"frames": frames, "frames_without_learned": empty,
              "calibration_rejected": rejected, "no_tof": int(pipe_counts.get("no_tof", 0)),
              "all_invalid_tof": int(pipe_counts.get("all_invalid_tof", 0)), **reasons}
    if not frames or (empty <= MOST * frames and rejected <= MOST * frames):
        return counts, None
    why = [f"{n} {_WHY[k].format(eps=eps)}" for k, n in
           sorted(reasons.items(), key=lambda kv: -kv[1]) if n > 0]
    what = f"no learned pixels in {empty} of {frames} frames" if empty > MOST * frames else \
        f"calibration rejected {rejected} of {frames} frames"
    line = f"{config}: {what}" + (f" ({'; '.join(why)})" if why else
                                  " (the scale was fitted: learned pixels were all dropped "
                                  "by the safeguards or lie outside the height band)")
    return counts, line


_WHY = {
    "below_eps": "frames with the model's output <= calibration.eps ({eps:g}) on every valid "
                 "ToF pixel",
    "no_valid_tof": "frames with too few valid ToF pixels to fit the scale "
                    "(calibration.min_coverage)",
    "scale_lost": "frames after the scale's hold ran out (calibration.max_hold_s)",
    "gated": "frames whose scale jump was rejected (calibration.gate_ratio)",
    "failed_fits": "frames whose fit failed",
}


def detector_health(semantics: dict[str, Any] | None, frames: int) -> str | None:
    """One line when a detector ran on ``frames`` frames and detected nothing at all."""
    if not semantics or semantics.get("kind") != "detector" or not frames:
        return None
    if semantics.get("detections", 0) > 0:
        return None
    return (f"semantics: the detector detected nothing in {frames} frames (check its input "
            f"size, score threshold and class names)")
