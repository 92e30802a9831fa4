"""distill.core: one home for eq. 1, eq. 2, the normalisation and the class table, so that
the training targets and the robot's runtime cannot disagree."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import yaml

from distill.config import compose
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.core.validity import ValidityConfig, valid_mask
from distill.data.depth import invalid_mask
from distill.data.framestore import Frame, FrameRef
from distill.data.hybrid import SOURCE_TEACHER, SOURCE_TOF, HybridConfig, build_target
from distill.data.synthetic.world import SyntheticWorld, world_config
from distill.runtime.backend import Inference
from distill.runtime.backproject import CloudConfig
from distill.runtime.fuse import SOURCE_LEARNED
from distill.runtime.fuse import SOURCE_TOF as RUNTIME_TOF
from distill.runtime.pipeline import (
    FusionPipeline,
    LidarSpec,
    PipelineConfig,
    RuntimeFrame,
    named_config,
)
from distill.runtime.safeguards import SafeguardConfig

ROOT = Path(__file__).resolve().parents[1]


class Teacher:
    """A relative model that returns a fixed raw output of its kind."""

    def __init__(self, raw, kind):
        self.raw, self.kind = raw, kind

    def infer(self, rgb):
        return Inference(self.raw, self.kind, None, 1e-4)


@pytest.mark.parametrize("kind", ["relative_depth", "relative_disparity"])
def test_training_target_and_runtime_agree_on_validity_scale_and_fused_depth(kind):
    """The same frame through the training target (eq. 1-3, distill.data.hybrid) and
    through the runtime (FusionPipeline on every pixel, safeguards off, the fit that matches
    the kind): the same valid ToF pixels, the same scale, the same fused depth."""
    cfg = compose("synth", ["scene=corridor", "out=x", "rig.width=80", "rig.height=60"])
    world = SyntheticWorld(world_config(cfg), seed=2)
    f = world.frame(4)
    h, w = f.gt.shape
    yy, xx = np.mgrid[0:h, 0:w]
    err = 1.0 + 0.08 * np.sin(xx / 9.0) * np.cos(yy / 7.0)
    with np.errstate(divide="ignore"):
        raw = (f.gt * err / 3.0 if kind == "relative_depth"
               else np.where(f.gt > 0, 3.0 / (f.gt * err) + 0.2, 0.0)).astype(np.float32)
    conf = f.tof.conf.copy()
    conf[::7, ::5] = 0.5                       # exactly tau: valid for both
    tof = f.tof.depth.copy()
    tof[::11, ::3] = 5.0                       # exactly d_max: invalid for both
    store_frame = Frame(FrameRef("seq", 0), f.stamp_ns, f.pose, f.rgb, tof, conf,
                        teacher=raw)
    hcfg = HybridConfig(disparity_weighting="uniform", d_max_teacher=10.0)
    target, align = build_target(store_frame, kind, hcfg)
    assert align is not None and align.ok

    lid = world.lidar
    frame = RuntimeFrame(f.stamp_ns * 1e-9, f.pose, world.camera.K, world.T_base_camera,
                         f.rgb, tof, conf, f.scan,
                         LidarSpec(lid.angle_min, lid.angle_increment, lid.range_min,
                                   lid.range_max, lid.T_base_lidar))
    base = PipelineConfig(cloud=CloudConfig(stride=1), safeguards=SafeguardConfig.off(),
                          learned_max=hcfg.d_max_teacher,
                          validity=ValidityConfig(hcfg.tau, hcfg.d_min, hcfg.d_max))
    base.calibration.rule = "median" if kind == "relative_depth" else "lsq"
    res = FusionPipeline(named_config("L+D", base), Teacher(raw, kind)).step(frame)

    assert res.fused.shape == (h, w)
    np.testing.assert_array_equal(res.source == RUNTIME_TOF, target.source == SOURCE_TOF)
    assert (tof == 5.0).any() and not (target.source[tof == 5.0] == SOURCE_TOF).any()
    np.testing.assert_array_equal(res.source == SOURCE_LEARNED,
                                  target.source == SOURCE_TEACHER)
    assert res.scale.scale == pytest.approx(align.scale, rel=1e-9)
    assert res.scale.shift == pytest.approx(align.shift, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(res.fused, target.depth, rtol=1e-5, atol=1e-6)


def test_eq2_is_the_same_test_everywhere():
    d = np.array([0.0, 0.05, 0.0500001, 2.0, 4.9999, 5.0, 5.1, np.nan, np.inf, -1.0],
                 np.float32)
    ok, _ = valid_mask(d, None, ValidityConfig(d_min=0.0, d_max=5.0))
    np.testing.assert_array_equal(invalid_mask(d), ~ok)      # the invalidity statistics
    assert not ok[5] and ok[4]                              # 5.0 m itself is invalid
    c = np.full(d.shape, 0.5, np.float16)                   # tau in conf's own precision
    assert valid_mask(d, c, ValidityConfig())[0][3]
    c8 = np.full(d.shape, 0, np.uint8)
    assert not valid_mask(d, c8, ValidityConfig())[0].any()


def test_teacher_configs_normalise_like_the_student():
    for p in sorted((ROOT / "conf" / "teacher").glob("*.yaml")):
        spec = yaml.safe_load(p.read_text())
        inp = spec.get("input") or {}
        if "mean" in inp or "std" in inp:
            assert tuple(inp["mean"]) == IMAGENET_MEAN, p.name
            assert tuple(inp["std"]) == IMAGENET_STD, p.name


def test_core_imports_only_numpy_and_itself():
    for p in sorted((ROOT / "distill" / "core").glob("*.py")):
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for n in names:
                top = n.split(".")[0]
                ok = top in {"__future__", "dataclasses", "numpy", "math", "typing"} or \
                    n.startswith("distill.core")
                assert ok, f"{p.name} imports {n}"
