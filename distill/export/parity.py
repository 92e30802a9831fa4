"""Parity of an exported artifact against the PyTorch student on real frames.

For N frames of a frame store (at the export size): the maximum absolute depth difference
in metres, the RMSE of the artifact's depth against PyTorch's, and the share of pixels whose
segmentation class agrees. Thresholds are per precision (``export.parity`` in
``conf/export.yaml``); an artifact over any threshold, or with a non-finite output, fails.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass
class ParityThresholds:
    max_abs_m: float
    rmse_m: float
    seg_agreement: float


def reference_outputs(student: torch.nn.Module, images: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """PyTorch FP32 outputs (depth, seg labels) for (N, 3, H, W) images, one at a time."""
    student = student.eval().float()
    depth, seg = [], []
    with torch.no_grad():
        for x in images:
            out = student(torch.from_numpy(x[None]))
            depth.append(out.depth.numpy()[0, 0])
            seg.append(out.seg_logits.argmax(1).numpy()[0])
    return np.stack(depth), np.stack(seg)


def run_artifact(session: Any, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An ONNX Runtime session's (depth, seg labels), one image at a time."""
    depth, seg = [], []
    for x in images:
        d, s = session.run(["depth", "seg_logits"], {"image": x[None]})
        depth.append(np.asarray(d, np.float32)[0, 0])
        seg.append(np.asarray(s).argmax(1)[0])
    return np.stack(depth), np.stack(seg)


def compare(ref: tuple[np.ndarray, np.ndarray], got: tuple[np.ndarray, np.ndarray],
            limits: ParityThresholds) -> dict[str, Any]:
    (rd, rs), (gd, gs) = ref, got
    finite = bool(np.isfinite(gd).all())
    diff = np.abs(np.where(np.isfinite(gd), gd, np.inf) - rd)
    res = {
        "frames": int(len(rd)),
        "finite": finite,
        "depth_max_abs_m": float(diff.max()) if finite else None,
        "depth_rmse_m": float(np.sqrt(np.mean(diff ** 2))) if finite else None,
        "seg_agreement": float((gs == rs).mean()),
        "thresholds": {"max_abs_m": limits.max_abs_m, "rmse_m": limits.rmse_m,
                       "seg_agreement": limits.seg_agreement},
    }
    res["passed"] = bool(finite and res["depth_max_abs_m"] <= limits.max_abs_m
                         and res["depth_rmse_m"] <= limits.rmse_m
                         and res["seg_agreement"] >= limits.seg_agreement)
    return res
