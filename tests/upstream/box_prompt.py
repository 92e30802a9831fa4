"""What the SAM and SAM 2 references share: their frame and box, the zero-mean mask weights
that keep a random decoder's mask off the whole frame, and the predictor's answer saved for
the tests (``frame.npy``, ``box.npy``, ``reference.npy``: the mask with the best predicted
IoU, ``scores.npy``: the predicted IoUs)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

BOX = np.array([36, 26, 104, 84], np.float32)


def frame() -> np.ndarray:
    """A dark room with a bright box in it, and noise, 96 x 128 (4:3 like a camera)."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(20, 60, (96, 128, 3)).astype(np.uint8)
    rgb[30:80, 40:100] = rng.integers(180, 240, (50, 60, 3))
    return rgb


def spread_masks(mask_decoder: torch.nn.Module) -> None:
    """Zero-mean weights for the masks' hypernetworks, so a mask is not the whole frame."""
    with torch.no_grad():
        for mlp in mask_decoder.output_hypernetworks_mlps:
            torch.nn.init.normal_(mlp.layers[-1].weight, 0.0, 1.0)
            torch.nn.init.zeros_(mlp.layers[-1].bias)


def save_reference(out: Path, predictor: Any) -> None:
    """The upstream predictor's masks for :data:`BOX` on :func:`frame`, into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rgb = frame()
    np.save(out / "frame.npy", rgb)
    np.save(out / "box.npy", BOX)
    predictor.set_image(rgb)
    masks, scores, _ = predictor.predict(box=BOX, multimask_output=True)
    np.save(out / "reference.npy", np.asarray(masks[int(np.argmax(scores))]) > 0)
    np.save(out / "scores.npy", np.asarray(scores))
