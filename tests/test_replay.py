"""`distill run`: the runtime over a synthetic frame store, with truth columns."""

from __future__ import annotations

import json

import numpy as np
import pytest

from distill.cli.main import main
from distill.config import compose
from distill.data.synthetic.generate import generate, job_from_config
from distill.runtime.replay import LabelBackend, replay


@pytest.fixture(scope="module")
def glass(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay") / "glass"
    generate(job_from_config(compose("synth", [
        f"out={root}", "scene=glass_corridor", "frames=30", "sequence_length=30", "seed=2",
        "rig.width=160", "rig.height=120", "workers=0"])), progress=False)
    return root


def test_learned_depth_adds_coverage_over_lidar_and_truth_says_how_much_is_real(glass,
                                                                               tmp_path):
    res = replay(glass, ["L", "L+S", "L+D"], LabelBackend("relative_depth"), out=tmp_path)
    c = res["configs"]
    assert res["frames"] == 30 and res["truth"] is True
    assert c["L"]["iou_ref"] == 1.0 and c["L"]["detection_ref"] == 1.0
    assert c["L"]["fpr_ref"] == 0.0 and c["L"]["occupied_delta_vs_ref"] == 0.0
    assert c["L+D"]["occupied_mean"] > c["L+S"]["occupied_mean"] > c["L"]["occupied_mean"]
    assert c["L+D"]["learned_fraction"] > 0.3 and c["L"]["learned_fraction"] == 0.0
    assert c["L+D"]["detection_ref"] > 0.95          # additive: LiDAR cells are kept
    for k in ("precision", "recall", "iou_truth"):
        assert 0.0 < c["L+D"][k] <= 1.0
    assert c["L"]["precision"] > 0.7                  # LiDAR hits land on true obstacles
    assert c["L+D"]["recall"] > c["L"]["recall"]      # depth sees more of the true obstacles
    assert c["L+D"]["scale_health"]["fits"] > 0 and c["L+D"]["ms"]["costmap"] > 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["configs"]) == {"L", "L+S", "L+D"}
    assert "| L+D |" in (tmp_path / "table.md").read_text()
    from PIL import Image

    gif = Image.open(tmp_path / "costmap_overlay.gif")
    assert gif.n_frames > 1
    png = np.asarray(Image.open(tmp_path / "costmap_overlay.png"))
    assert (png == (60, 140, 255)).all(-1).any()      # learned-depth cells in their colour


def test_run_command_and_its_errors(glass, tmp_path, capsys):
    assert main(["run", f"store={glass}", "configs=[L,L+S]", "backend.kind=none",
                 f"out={tmp_path}/o", "max_frames=5"]) == 0
    assert "| L+S |" in capsys.readouterr().out
    assert main(["run", f"store={glass}", "configs=[L,L+D]", "backend.kind=none"]) == 2
    assert main(["run", f"store={glass}", "configs=[L,X]", f"out={tmp_path}/x"]) == 2
