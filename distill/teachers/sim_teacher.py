"""The synthetic world's simulated teacher as a labelling teacher: it reads a frame's true
depth and adds the simulated errors (per-frame scale and shift, a smooth error field,
blurred edges; :mod:`distill.data.synthetic.teacher`). Glass mistakes need the surface
behind the glass, which a store does not keep, so only ``distill data synth`` makes them.
Each frame's draws depend only on (seed, sequence, index)."""

from __future__ import annotations

import zlib

import numpy as np

from distill.config import ConfigError
from distill.data.framestore import Frame
from distill.data.synthetic.teacher import TeacherSimConfig, predict_from_depth


class SimTeacher:
    needs: tuple[str, ...] = ("gt",)

    def __init__(self, cfg: TeacherSimConfig | None = None, seed: int = 0):
        self.cfg = cfg or TeacherSimConfig()
        self.kind = self.cfg.kind
        self.seed = int(seed)
        self.name = f"simulated_{self.kind}"

    def predict(self, rgb: np.ndarray, frames: list[Frame]) -> np.ndarray:
        out = []
        for fr in frames:
            if fr.gt is None:
                raise ConfigError(f"{fr.ref}: teacher=sim needs true depth (gt) in the store")
            key = [self.seed, zlib.crc32(fr.ref.seq.encode()), int(fr.ref.index)]
            out.append(predict_from_depth(fr.gt, self.cfg, np.random.default_rng(key)))
        return np.stack(out)
