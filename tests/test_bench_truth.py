"""benchmarks/bench_truth.py: the truth table's command, on a tiny live replay."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_truth",
                                                  ROOT / "benchmarks" / "bench_truth.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_truth_table_writes_every_model_variant_scene_and_config(tmp_path, capsys):
    bench = _bench()
    res = bench.main(["--scenes", "corridor", "--seeds", "3", "--frames", "4",
                      "--size", "48", "64", "--variant", "floor",
                      "safeguards.floor_margin=0.3", "--variant", "tof",
                      "safeguards.tof_edge_ratio=1.15", "--out", str(tmp_path),
                      "--no-progress"])
    printed = capsys.readouterr().out
    assert "wall time" in printed and "| teacher | floor | L+D |" in printed
    m = json.loads((tmp_path / "truth.json").read_text())
    assert set(m) == set(res) >= {"scenes", "seeds", "frames", "size", "configs", "models",
                                  "variants", "metrics", "wall_s", "results", "argv"}
    assert (tmp_path / "truth.md").read_text().strip() in printed
    assert m["variants"] == {"base": [], "floor": ["safeguards.floor_margin=0.3"],
                             "tof": ["safeguards.tof_edge_ratio=1.15"]}
    assert m["configs"] == ["L", "L+S", "L+D"] and m["shared_configs"] == ["L", "L+S"]
    assert m["size"] == [48, 64] and m["seeds"] == [3] and m["wall_s"] > 0
    for v in ("base", "floor", "tof"):
        for c in ("L", "L+S", "L+D"):
            r = m["results"]["teacher"][v]["corridor"][c]
            assert set(r) == {"mean", "min", "max", "per_seed"} and set(r["per_seed"]) == {"3"}
            for k in m["metrics"]:
                assert k in r["mean"], (v, c, k)
    ld = m["results"]["teacher"]["base"]["corridor"]["L+D"]["mean"]
    assert 0.0 <= ld["precision"] <= 1.0
    for g in ("false_by_source", "false_by_class", "false_by_cause"):
        assert sum(ld[g].values()) == pytest.approx(ld["false_cells"]), g
    # L and L+S are shared by the variants; L's ratios are 1
    r = m["results"]["teacher"]
    assert r["base"]["corridor"]["L"] == r["floor"]["corridor"]["L"]
    assert r["base"]["corridor"]["L"]["mean"]["recall_seen_vs_L"] == 1.0
    # a variant on the ToF's own points has its own L+S row (and shares L)
    assert "| teacher | tof | L+S |" in printed and "| teacher | floor | L+S |" not in printed
    assert r["tof"]["corridor"]["L"] == r["base"]["corridor"]["L"]


def test_variants_need_a_name_and_safeguard_or_calibration_keys():
    bench = _bench()
    assert bench.variants_of([["p", "safeguards.persistence=[3,5]"]]) == {
        "base": [], "p": ["safeguards.persistence=[3,5]"]}
    for bad in (["safeguards.floor_margin=0.3"], ["x", "costmap.resolution=0.1"],
                ["base", "calibration.rule=robust"]):
        with pytest.raises(SystemExit):
            bench.variants_of([bad])
