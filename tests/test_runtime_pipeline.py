"""FusionPipeline on synthetic-world frames: the bootstrap end to end, and degraded input."""

from __future__ import annotations

import numpy as np
import pytest

from distill.config import compose
from distill.data.synthetic.world import SyntheticWorld, world_config
from distill.runtime.backend import Inference
from distill.runtime.costmap import LETHAL
from distill.runtime.fuse import SOURCE_LEARNED, SOURCE_TOF
from distill.runtime.pipeline import (
    FusionPipeline,
    LidarSpec,
    PipelineConfig,
    RuntimeFrame,
    named_config,
)


class HalfTruth:
    """A relative-depth 'model' that predicts half the true depth at 48 x 64: calibration
    (eq. 1, the bootstrap) must find 2."""

    kind = "relative_depth"

    def __init__(self):
        self.gt = None

    def infer(self, rgb):
        import cv2

        small = cv2.resize(self.gt, (64, 48), interpolation=cv2.INTER_NEAREST)
        return Inference(0.5 * small, "relative_depth", None, 1e-4)


@pytest.fixture(scope="module")
def world():
    cfg = compose("synth", ["scene=glass_corridor", "out=x", "rig.width=128",
                            "rig.height=96"])
    return SyntheticWorld(world_config(cfg), seed=5)


def _frame(world, index, backend=None, **changes):
    f = world.frame(index)
    if backend is not None:
        backend.gt = f.gt
    lid = world.lidar
    kw = dict(stamp_s=f.stamp_ns * 1e-9, pose=f.pose, K=world.camera.K,
              T_base_camera=world.T_base_camera, rgb=f.rgb, tof=f.tof.depth, conf=f.tof.conf,
              scan=f.scan, lidar=LidarSpec(lid.angle_min, lid.angle_increment, lid.range_min,
                                           lid.range_max, lid.T_base_lidar))
    kw.update(changes)
    return RuntimeFrame(**kw), f


def test_learned_depth_fills_only_the_tof_holes_at_the_right_scale(world):
    be = HalfTruth()
    pipe = FusionPipeline(named_config("L+D"), be)
    for i in range(3):
        frame, truth = _frame(world, i, be)
        res = pipe.step(frame)
    assert res.scale.health == "ok" and res.scale.scale == pytest.approx(2.0, rel=0.05)
    valid = res.source == SOURCE_TOF
    assert 0.05 < res.coverage < 0.6            # the glass corridor loses most ToF pixels
    np.testing.assert_array_equal(res.fused[valid], frame.tof[valid])   # ToF kept as is
    filled = res.source == SOURCE_LEARNED
    assert filled.mean() > 0.2
    err = np.abs(res.fused[filled] - truth.gt[filled])
    assert np.median(err) < 0.15                 # the holes hold metric depth
    assert res.cloud.shape[1] == 3 and len(res.cloud) == len(res.cloud_source)
    assert set(res.timings_ms) >= {"validity", "inference", "calibration", "fusion",
                                   "backprojection", "costmap"}


def test_learned_depth_adds_obstacle_cells_over_lidar_alone(world):
    occupied = {}
    for name in ("L", "L+S", "L+D"):
        be = HalfTruth()
        pipe = FusionPipeline(named_config(name), be if name == "L+D" else None)
        for i in range(4):
            frame, _ = _frame(world, i, be)
            res = pipe.step(frame)
        occupied[name] = int((res.costmap == LETHAL).sum())
    assert occupied["L"] > 0
    assert occupied["L+D"] > occupied["L+S"] >= occupied["L"] * 0.9


def test_degraded_input_is_defined_and_counted(world):
    be = HalfTruth()
    pipe = FusionPipeline(named_config("L+D", PipelineConfig()), be)
    frame, _ = _frame(world, 0, be)
    pipe.step(frame)
    # all-invalid ToF: the last scale is held, learned depth still fills
    dead, _ = _frame(world, 1, be, tof=np.zeros_like(frame.tof))
    res = pipe.step(dead)
    assert res.scale.health == "held" and res.counts["all_invalid_tof"] == 1
    assert (res.source == SOURCE_LEARNED).any()
    # 1 % valid pixels: below the 5 % coverage floor, the scale is held as well
    sparse = np.zeros_like(frame.tof)
    keep = np.flatnonzero(frame.tof > 0)[::10][: int(0.01 * frame.tof.size)]
    sparse.flat[keep] = frame.tof.flat[keep]
    res = pipe.step(_frame(world, 1, be, tof=sparse)[0])
    assert res.coverage <= 0.011 and res.scale.health == "held"
    # NaN / inf / negative depth and a missing confidence image
    bad = frame.tof.copy()
    bad[:10] = np.nan
    bad[10:20] = np.inf
    bad[20:30] = -1.0
    res = pipe.step(_frame(world, 2, be, tof=bad, conf=None)[0])
    assert res.counts["no_confidence"] == 1
    assert not (res.source[:30] == SOURCE_TOF).any()
    # a scan with NaN/inf, a pose jump beyond the window, an out-of-order stamp
    scan = frame.scan.copy()
    scan[::7] = np.nan
    scan[1::7] = np.inf
    far, _ = _frame(world, 3, be, scan=scan, pose=(frame.pose[0] + 50.0, frame.pose[1],
                                                   frame.pose[2]), stamp_s=-1.0)
    res = pipe.step(far)
    assert res.counts["window_resets"] == 1 and res.counts["out_of_order"] == 1
    assert res.counts["dropped_nonfinite"] > 0
    with pytest.raises(ValueError, match="needs a depth backend"):
        FusionPipeline(named_config("L+D"))
    with pytest.raises(ValueError, match="one of"):
        named_config("L+X")


def test_every_named_configuration_file_composes(tmp_path):
    """conf/runtime/ holds one file per named configuration; each builds a valid
    PipelineConfig (its costmap settings pass CostmapConfig's checks), and a file with an
    unknown key or class is refused with its name."""
    from pathlib import Path

    from distill.runtime.pipeline import CONFIGS, _read_named

    files = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "conf" /
                                     "runtime").glob("*.yaml"))
    assert files == sorted(CONFIGS)
    assert {"L", "L+S", "L+D", "D", "L+D+dyn", "Base", "A1", "A6"} <= set(files)
    for name in files:
        cfg = named_config(name)
        assert isinstance(cfg.use_lidar, bool) and isinstance(cfg.use_learned, bool)
        assert cfg.costmap.inscribed_radius <= cfg.costmap.inflation_radius
    bad = tmp_path / "X.yaml"
    bad.write_text("use_lidar: true\ncostmap:\n  class_radii: {dragon: 1.0}\n")
    with pytest.raises(ValueError, match="X.yaml: costmap.class_radii: unknown classes"):
        _read_named(bad)
    bad.write_text("use_lidars: true\n")
    with pytest.raises(ValueError, match="X.yaml: expected a mapping with keys"):
        _read_named(bad)


def test_the_corridor_ablation_configurations(world):
    from distill.core.classes import FURNITURE, GLASS, PERSON, WALL
    from distill.runtime.pipeline import CONFIGS

    base, a4, a5 = named_config("Base"), named_config("A4"), named_config("A5")
    assert base.costmap.inflation_radius == 0.09 and not base.use_learned   # the paper's
    assert base.costmap.inscribed_radius <= 0.09
    assert named_config("A1").costmap.corridor_inflation and not a4.use_tof
    radii = a5.costmap.class_radii
    assert a5.class_aware and radii == named_config("A6").costmap.class_radii
    assert radii[PERSON] > radii[GLASS] > radii[FURNITURE] > radii[WALL]  # the paper's order
    assert {"Base", "A1", "A2", "A3", "A4", "A5", "A6", "L+D+dyn"} <= set(CONFIGS)
    dyn = named_config("L+D+dyn")
    assert dyn.class_aware and dyn.use_learned and dyn.costmap.class_radii[2] > \
        dyn.costmap.inflation_radius                 # people inflated wider than the rest
    be = HalfTruth()
    frame, truth = _frame(world, 0, be, labels=None)
    frame.labels = truth.seg
    res = FusionPipeline(a4, be).step(frame)
    assert not (res.source == SOURCE_TOF).any() and (res.source == SOURCE_LEARNED).any()
    pipe = FusionPipeline(a5, be)
    pipe.step(frame)
    cls = pipe.costmap.classes[pipe.costmap.layer == LETHAL]
    assert (cls != 255).any()                      # depth cells carry their class


def test_detector_labels_drive_only_the_class_aware_inflation(world):
    """RuntimeFrame.class_labels (a detector's) give the costmap's classes, while the
    segmentation labels keep serving the safeguards."""
    from distill.core.classes import PERSON

    be = HalfTruth()
    frame, truth = _frame(world, 0, be, labels=None)
    frame.labels = truth.seg
    frame.class_labels = np.full(truth.seg.shape, PERSON, np.uint8)   # "all person"
    pipe = FusionPipeline(named_config("A5"), be)
    pipe.step(frame)
    depth_cells = (pipe.costmap.layer == LETHAL) & (pipe.costmap.classes != 255)
    assert depth_cells.any() and (pipe.costmap.classes[depth_cells] == PERSON).all()
    plain = FusionPipeline(named_config("A5"), be)
    frame.class_labels = None
    plain.step(frame)
    cls = plain.costmap.classes[(plain.costmap.layer == LETHAL) & (plain.costmap.classes != 255)]
    assert (cls != PERSON).any()                     # the segmentation's classes otherwise


class WallHead(HalfTruth):
    """HalfTruth with a segmentation head that calls every pixel wall."""

    def infer(self, rgb):
        out = super().infer(rgb)
        out.labels = np.full(out.depth.shape, 1, np.uint8)   # WALL
        return out


def test_the_model_head_labels_first_unless_the_frame_labels_are_asked_for(world):
    # the glass rule needs glass labels: a head that sees no glass keeps it off, whatever the
    # frame carries; frame_labels_first (distill sim oracle_labels=true) puts the frame's
    # labels, here the world's, in the head's place
    counts = {}
    for first in (False, True):
        be = WallHead()
        pipe = FusionPipeline(named_config("L+D"), be, frame_labels_first=first)
        for i in range(3):
            frame, truth = _frame(world, i, be)
            pipe.step(RuntimeFrame(**{**frame.__dict__, "labels": truth.seg}))
        counts[first] = pipe.counts.get("guard_glass_contact", 0)
    assert counts[False] == 0 and counts[True] > 100
