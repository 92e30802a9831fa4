"""distill data synth: the store it writes, its statistics, reuse and worker independence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from distill.config import compose
from distill.data.framestore import FrameStore, FrameStoreError
from distill.data.synthetic.generate import generate, job_from_config, run
from distill.data.true_occupancy import read_dynamic

TINY = ["rig.width=32", "rig.height=24", "rig.lidar_increment_deg=5"]


def job(out, *extra):
    return job_from_config(compose("synth", [f"out={out}", "frames=6", "sequence_length=3",
                                             "workers=0", *TINY, *extra]))


def test_store_layout_splits_and_stats(tmp_path):
    out = tmp_path / "corr"
    stats = generate(job(out), progress=False)
    store = FrameStore(out)
    assert store.sequences == ["corridor_000", "corridor_001"]
    assert store.validate() == {"ok": 6}
    assert [str(r) for r in store.frames("val")] == [f"corridor_001/{i:06d}" for i in range(3)]
    assert store.meta.teacher_kind == "relative_depth" and store.meta.lidar.num_beams == 72
    fr = store.read(store.frames()[0])
    assert fr.rgb.shape == (24, 32, 3) and fr.pose is not None
    m = store.read_map("corridor_000")
    assert m.resolution == 0.05 and (m.grid == 1).any()
    dyn = read_dynamic(out / "corridor_000" / "dynamic.csv")
    assert sorted(dyn) == [0, 1, 2] and dyn[0].shape[1] == 7
    saved = json.loads((out / "stats.json").read_text())
    assert saved == json.loads(json.dumps(stats))
    for key in ("tof_invalid_fraction", "tof_invalid_by_class", "tof_invalid_causes",
                "confidence_histogram", "lidar", "teacher", "target_source", "timing"):
        assert key in saved
    assert 0 <= saved["tof_invalid_fraction"]["mean"] <= 1
    assert sum(saved["confidence_histogram"]["fraction"]) == pytest.approx(1.0)
    assert saved["teacher"]["abs_rel_truth_aligned"]["n"] == 6


def test_rerun_reuses_same_config_and_refuses_a_different_one(tmp_path, caplog):
    caplog.set_level("INFO", logger="distill")
    out = tmp_path / "s"
    cfg = compose("synth", [f"out={out}", "frames=2", "workers=0", *TINY])
    assert run(cfg) == 0
    mtime = (out / "dataset.yaml").stat().st_mtime_ns
    assert run(cfg) == 0
    assert "up to date" in caplog.text
    assert (out / "dataset.yaml").stat().st_mtime_ns == mtime
    with pytest.raises(FrameStoreError, match="different config"):
        run(compose("synth", [f"out={out}", "frames=2", "workers=0", "seed=5", *TINY]))
    assert run(compose("synth", [f"out={out}", "frames=3", "workers=0", "sequence_length=1",
                                 "overwrite=true", *TINY])) == 0
    assert FrameStore(out).sequences == ["corridor_000", "corridor_001", "corridor_002"]


def test_workers_do_not_change_the_result(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    generate(job(a, "frames=4", "scene=lobby"), progress=False)
    jb = job(b, "frames=4", "scene=lobby")
    jb.workers = 2
    generate(jb, progress=False)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) > 30
    for rel in files:
        if rel.name == "stats.json":
            sa, sb = (json.loads((x / rel).read_text()) for x in (a, b))
            sa.pop("timing"), sb.pop("timing")
            assert sa == sb
        else:
            assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_bad_config_values_are_named(tmp_path):
    with pytest.raises(ValueError, match="out: give the output folder"):
        job_from_config(compose("synth", []))
    with pytest.raises(ValueError, match=r"rig: unknown keys \['fov'\]"):
        job(tmp_path / "x", "+rig.fov=3")
    with pytest.raises(ValueError, match="unknown keys"):
        job(tmp_path / "x", "+scene.windows=3")


SCENE_FILES = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "conf" /
                                       "scene").glob("*.yaml"))


@pytest.mark.parametrize("scene", SCENE_FILES)
def test_every_scene_renders(tmp_path, scene):
    stats = generate(job(tmp_path / scene, "frames=2", f"scene={scene}"), progress=False)
    assert stats["frames"] == 2 and np.isfinite(stats["tof_invalid_fraction"]["mean"])


def test_extra_truth_modalities(tmp_path):
    out = tmp_path / "n"
    generate(job(out, "frames=2", "scene=nav_corridor", "extra_modalities=[normal,material]",
                 "trajectory.sway=0", "trajectory.yaw_jitter=0", "trajectory.start_fraction=0"),
             progress=False)
    store = FrameStore(out)
    fr = store.read(store.frames()[0])
    assert fr.normal.shape == (24, 32, 3) and fr.material.dtype == np.uint8
    # the floor's normal points up: in the optical frame (y down) that is about -y
    floor = fr.seg == 0
    assert np.allclose(fr.normal[floor].mean(0), [0, -1, 0], atol=0.1)
    names = store.meta.extra["materials"]
    assert {names[m] for m in np.unique(fr.material[floor])} == {"floor_tile_matte"}
    with pytest.raises(ValueError, match="extra_modalities"):
        job(out, "extra_modalities=[albedo]")


def test_in_process_runs_with_different_configs_do_not_share_scenes(tmp_path):
    from distill.data.framestore import FrameRef
    from distill.data.synthetic.world import SyntheticWorld

    generate(job(tmp_path / "a", "frames=1", "scene=corridor"), progress=False)
    jb = job(tmp_path / "b", "frames=1", "scene=nav_corridor")
    generate(jb, progress=False)
    stored = FrameStore(tmp_path / "b").read(FrameRef("nav_corridor_000", 0))
    fresh = SyntheticWorld(jb.world, jb.seed, 0).frame(0)
    assert np.abs(stored.gt - fresh.gt).max() < 1e-3
