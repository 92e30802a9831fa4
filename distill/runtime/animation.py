"""Animated GIFs of per-frame pictures (the costmap overlay, the closed-loop top view)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from distill.core.errors import InputError


def save_gif(frames: list[np.ndarray], path: str | Path, max_frames: int = 60,
             duration_ms: int = 100) -> None:
    """Write RGB uint8 ``frames`` as a looping GIF, evenly thinned to at most ``max_frames``."""
    if not frames:
        raise InputError(f"{path}: no frames to animate")
    from PIL import Image

    pick = frames[:: max(1, int(np.ceil(len(frames) / max_frames)))]
    images = [Image.fromarray(f) for f in pick]
    images[0].save(Path(path), save_all=True, append_images=images[1:], duration=duration_ms,
                   loop=0)
