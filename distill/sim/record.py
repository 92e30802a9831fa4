"""Closed-loop episodes written as a frame store: a route recording (``distill sim record=``).

On a real robot the route a specialist is fine-tuned on is recorded by driving it; here the
simulation drives it (ground truth as the depth source is an expert driver) and every control
step's rendered sensors become one frame: RGB, ToF depth and confidence, true depth, the
simulated teacher, labels, the LiDAR scan and the pose. One sequence per episode
(``<source>_seed<N>``), the true occupancy (``map.yaml``, ``dynamic.csv``) beside it, and the
last ``val_fraction`` of the episodes held out as the ``val`` split. The frames follow the
poses a controller actually visits (slaloming round pillars, close to walls), which a fixed
synthetic trajectory never does.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from distill.core.errors import InputError
from distill.data.framestore import FrameStoreError, FrameStoreWriter, StoreMeta
from distill.data.synthetic.generate import SYNTH_MODALITIES
from distill.data.synthetic.occupancy import static_map
from distill.data.synthetic.world import SyntheticWorld, SynthFrame
from distill.data.true_occupancy import DYNAMIC_HEADER


class EpisodeRecorder:
    """Collects the frames of episodes; :meth:`close` writes the index and the splits."""

    def __init__(self, root: str | Path, world: SyntheticWorld, dt: float,
                 val_fraction: float = 0.1, overwrite: bool = False, source: str = ""):
        self.root = Path(root)
        if not 0.0 <= val_fraction < 1.0:
            raise InputError(f"sim.record_val_fraction must be in [0, 1), got {val_fraction}")
        if (self.root / "dataset.yaml").exists() and not overwrite:
            raise FrameStoreError(f"sim.record={self.root}: a frame store exists already "
                                  f"(record_overwrite=true replaces it)")
        if overwrite and (self.root / "dataset.yaml").exists():
            import shutil

            shutil.rmtree(self.root)
        cfg = world.cfg
        meta = StoreMeta(
            name=f"{world.scene.name}_drive", camera=world.camera,
            T_base_camera=world.T_base_camera, lidar=world.lidar, modalities=SYNTH_MODALITIES,
            teacher_kind=cfg.teacher.kind, teacher_name="simulated_teacher", fps=1.0 / dt,
            source=f"distill sim closed-loop episodes, scene {world.scene.name}{source}",
            extra={"generator": "distill sim record", "band": list(cfg.band)})
        self.writer = FrameStoreWriter(self.root, meta, overwrite=True)
        self.val_fraction = float(val_fraction)
        self.episodes: list[str] = []
        self._dynamic: list[list[Any]] = []
        self.frames = 0

    def begin(self, seq: str) -> None:
        self.episodes.append(seq)
        self.writer.add_sequence(seq)
        self._dynamic = []

    def add(self, k: int, f: SynthFrame) -> None:
        """Frame ``k`` of the current episode."""
        seq = self.episodes[-1]
        self.writer.write(seq, k, f.stamp_ns, f.pose, rgb=f.rgb, tof=f.tof.depth,
                          conf=f.tof.conf, gt=f.gt, teacher=f.teacher, seg=f.seg, scan=f.scan)
        for obj, cls, c in f.moving:
            self._dynamic.append([k, obj, cls, *(round(float(v), 4) for v in c)])
        self.frames += 1

    def end(self, world: SyntheticWorld) -> None:
        """The current episode's truth: the static map and the moving objects."""
        seq = self.episodes[-1]
        self.writer.write_map(seq, static_map(world.scene, band=world.cfg.band))
        with (self.root / seq / "dynamic.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(DYNAMIC_HEADER)
            w.writerows(self._dynamic)

    def close(self) -> Path:
        n = len(self.episodes)
        n_val = 0 if n < 2 or self.val_fraction == 0 else \
            min(n - 1, max(1, math.ceil(n * self.val_fraction)))
        splits = {"train": self.episodes[:n - n_val]}
        if n_val:
            splits["val"] = self.episodes[n - n_val:]
        self.writer.meta.splits = splits
        self.writer.close()
        return self.root
