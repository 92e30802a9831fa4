"""The ToF failure model is calibrated against the paper's recordings (fresh seeds).

Paper: a Femto Bolt returns invalid depth (d = 0 or d > 5 m, per pixel, averaged over
frames) on 45 % of pixels over a corridor recording and 78 % over a glass-door / polished
floor segment; lobby and furnished rooms are mostly valid. The seeds here were not used
while tuning the defaults (tuning used 11..44 and 1001..4004).
"""

from __future__ import annotations

import numpy as np
import pytest

from distill.config import compose
from distill.data.synthetic.generate import generate, job_from_config
from distill.data.synthetic.tof import invalid_fraction
from distill.data.synthetic.world import SyntheticWorld, world_config

TARGETS = {"corridor": (0.45, 0.05), "glass_corridor": (0.78, 0.05)}
MOSTLY_VALID = {"lobby": 0.30, "rooms": 0.25}


def sequence_invalid(scene: str, seed: int, size=(120, 160), step=20) -> float:
    cfg = world_config(compose("synth", ["out=unused", f"scene={scene}",
                                         f"rig.height={size[0]}", f"rig.width={size[1]}"]))
    w = SyntheticWorld(cfg, seed=seed)
    return float(np.mean([invalid_fraction(w.frame(i).tof.depth) for i in range(0, 300, step)]))


@pytest.mark.parametrize("scene", sorted(TARGETS))
def test_corridor_invalid_fraction_matches_the_paper(scene):
    target, tol = TARGETS[scene]
    values = [sequence_invalid(scene, seed) for seed in (7001, 7002)]
    assert abs(np.mean(values) - target) < tol, values


@pytest.mark.parametrize("scene", sorted(MOSTLY_VALID))
def test_lobby_and_rooms_are_mostly_valid(scene):
    values = [sequence_invalid(scene, seed) for seed in (7001, 7002)]
    assert max(values) < MOSTLY_VALID[scene], values


@pytest.mark.slow
@pytest.mark.parametrize("scene", sorted(TARGETS))
def test_full_size_sequences_through_the_generator(tmp_path, scene):
    """Every frame of three 300-frame sequences at 240x320, as ``distill data synth``."""
    target, tol = TARGETS[scene]
    cfg = compose("synth", [f"out={tmp_path / scene}", f"scene={scene}", "frames=900",
                            "seed=8123", "workers=2"])
    stats = generate(job_from_config(cfg), progress=False)
    assert abs(stats["tof_invalid_fraction"]["mean"] - target) < tol
