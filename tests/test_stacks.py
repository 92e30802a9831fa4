"""The named perception stacks P1-P4 (conf/stack/, distill.eval.stacks)."""

from __future__ import annotations

import json

import pytest

from distill.cli.main import main
from distill.config import compose
from distill.core.errors import InputError
from distill.eval.replay import LabelBackend
from distill.eval.stacks import StackSpec, check_depth, cost, semantics_for, stack_spec

P2 = StackSpec("P2", "relative", detector=True)
P3 = StackSpec("P3", "relative", detector=True, segmenter=True)


class Student:
    """A backend with a segmentation output, as OnnxBackend on a student bundle."""

    seg_name = "seg_logits"
    name = "onnxruntime"


@pytest.mark.parametrize("name,depth,detector,segmenter", [
    ("P1", "relative", False, False), ("P2", "relative", True, False),
    ("P3", "relative", True, True), ("P4", "student", False, False)])
def test_the_stack_files_say_what_runs(name, depth, detector, segmenter):
    s = stack_spec(dict(compose("run", [f"stack={name}"]).stack))
    assert s == StackSpec(name, depth, detector, segmenter)
    assert stack_spec(dict(compose("run", []).stack)).name is None


def test_a_stack_with_a_detector_becomes_the_replays_semantics():
    assert semantics_for(P2, {"kind": "none"}, synthetic=True)["kind"] == "sim"
    sem = semantics_for(P3, {"kind": "none", "detector": "d.yaml", "segmenter": "s.yaml"},
                        synthetic=False)
    assert sem["kind"] == "onnx" and sem["refine"] is True
    assert semantics_for(P2, {"kind": "sim"}, synthetic=True)["refine"] is False
    assert semantics_for(StackSpec(), {"kind": "truth"}, synthetic=True)["kind"] == "truth"
    with pytest.raises(InputError, match="stack=P2 needs a detector: semantics.detector="):
        semantics_for(P2, {"kind": "none"}, synthetic=False)
    with pytest.raises(InputError, match="stack=P3 needs a segmenter"):
        semantics_for(P3, {"kind": "none", "detector": "d.yaml"}, synthetic=False)
    with pytest.raises(InputError, match="stack=P1 runs no detector"):
        semantics_for(StackSpec("P1", "relative"), {"kind": "sim"}, synthetic=True)
    with pytest.raises(InputError, match="semantics.kind=truth contradicts it"):
        semantics_for(P2, {"kind": "truth"}, synthetic=True)
    with pytest.raises(InputError, match="segmenter: true needs detector: true"):
        StackSpec("PX", "relative", detector=False, segmenter=True)
    with pytest.raises(InputError, match="depth must be one of"):
        StackSpec("PX", "metric")


def test_the_depth_model_and_the_configurations_must_fit_the_stack():
    p1, p4 = StackSpec("P1", "relative"), StackSpec("P4", "student")
    check_depth(p1, LabelBackend("relative_disparity"), ["L", "L+D"])
    check_depth(p4, Student(), ["L", "A5"])
    check_depth(P2, LabelBackend("relative_disparity"), ["A5"])
    with pytest.raises(InputError, match="backend.kind=labels has no segmentation output"):
        check_depth(p4, LabelBackend("relative_disparity"), ["A5"])
    with pytest.raises(InputError, match="that is stack=P4"):
        check_depth(p1, Student(), ["L+D"])
    with pytest.raises(InputError, match=r"no semantics for the class-aware .*\['A5'\]"):
        check_depth(p1, LabelBackend("relative_disparity"), ["L", "A5"])


def test_the_stack_cost_adds_the_models_to_the_runtime():
    result = {"configs": {"L": {"ms": {"costmap": 1.0}},
                          "A5": {"ms": {"inference": 40.0, "fusion": 2.0, "costmap": 3.0}}},
              "semantics": {"ms_detector": 10.0, "ms_segmenter": 5.0,
                            "ms_segmenter_when_fired": 50.0, "trigger_rate": 0.1}}
    c = cost(P3, result)
    assert c["config"] == "A5" and c["ms_depth"] == 40.0 and c["ms_runtime"] == 5.0
    assert c["ms_total"] == pytest.approx(60.0) and c["fps"] == pytest.approx(1e3 / 60)
    assert c["trigger_rate"] == 0.1 and c["peak_rss_mb"] > 0
    assert cost(P2, result)["ms_segmenter_per_frame"] is None


def test_distill_run_with_a_stack_reports_its_cost(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "synthetic.scenes=[lobby]", "synthetic.frames=4", "stack=P3",
                 "configs=[A5]", "synthetic.size=[60,80]", "progress=false",
                 f"out={out}"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["semantics"]["refined"] and m["stack"]["name"] == "P3"
    assert m["stack"]["fps"] > 0 and 0 <= m["stack"]["trigger_rate"] <= 1
    assert m["stack"]["simulated"] == ["depth", "detector"]
    assert "stack P3 (A5):" in capsys.readouterr().out
    assert main(["run", "synthetic.scenes=[lobby]", "stack=P4", "configs=[A5]"]) == 2
    assert "stack=P4 runs the student" in capsys.readouterr().err
