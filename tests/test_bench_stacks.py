"""benchmarks/bench_stacks.py: the P1-P4 table's command on tiny stand-in networks, and the
stand-ins' signatures against the runtime's ONNX backends."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    sys.path.insert(0, str(ROOT / "benchmarks"))   # bench_stacks imports standins
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_stand_ins_load_in_the_runtimes_backends(tmp_path):
    from distill.runtime.backend import OnnxBackend
    from distill.runtime.detector import OnnxDetector
    from distill.runtime.segmenter import OnnxSegmenter

    built = _load("standins").build(tmp_path, depth=(28, 28), detector=(64, 64),
                                    segmenter=(64, 64))
    rgb = np.zeros((48, 64, 3), np.uint8)
    inf = OnnxBackend(built["depth"]).infer(rgb)
    assert inf.kind == "relative_disparity" and inf.depth.shape == (28, 28)
    assert (inf.depth > 0).all()   # softplus: a disparity
    assert len(OnnxDetector(built["detector"]).detect(rgb)) == 0   # YOLO's prior: quiet
    masks = OnnxSegmenter(built["segmenter"]).masks(rgb, np.array([[4, 4, 30, 40]]))
    assert len(masks) == 1 and masks[0].shape == (48, 64)


def test_the_stack_table_comes_from_one_command(tmp_path, capsys):
    _load("standins").build(tmp_path / "m", depth=(28, 28), detector=(64, 64),
                            segmenter=(64, 64))
    bench = _load("bench_stacks")
    out = tmp_path / "o"
    assert bench.main(["--stacks", "P1", "P2", "P3", "--seeds", "3", "4", "--frames", "3",
                       "--warmup", "1", "--standins", str(tmp_path / "m"),
                       "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    m = json.loads((out / "stacks.json").read_text())
    assert [r["stack"] for r in m["stacks"]] == ["P1", "P2", "P3"] and m["standin"]
    p1, p2, p3 = m["stacks"]
    assert p1["config"] == "L+D" and p2["config"] == p3["config"] == "A5"
    assert p1["ms_detector"] is None and p2["ms_detector"] > 0
    assert p2["ms_segmenter_per_frame"] is None and 0 <= p3["trigger_rate"] <= 1
    assert p3["per_seed"]["trigger_rate"] and len(m["runs"]["P3"]) == 2
    for r in m["stacks"]:
        assert r["frames"] == 3 and r["fps"] > 0 and r["peak_rss_mb"] > 0
        assert r["ms_total"] >= r["ms_depth"] > 0
    assert "| P3 | A5 |" in printed and "P3's mean cost per frame against P2's" in printed
    assert (out / "stacks.md").read_text().strip() in printed
