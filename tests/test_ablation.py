"""Recipes, data roles and the ablation pipeline (`distill ablate`) at the smoke scale."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from distill.cli.main import main
from distill.config import ConfigError, compose
from distill.data.roles import role_paths, roles_dataset
from distill.eval.ablation import load_graph, plan

RECIPES = ["v3", "v4", "v5", "v6_pretrain", "v6", "v7", "v8", "v9", "v9_route"]
# the main graph's phases (a phase is named after its recipe, but for the route specialist)
PHASES = [*RECIPES[:-1], "route"]


def _logic(cfg) -> dict:
    return {"backbone": cfg.model.backbone, "aug": dict(cfg.aug), "init_from": cfg.init_from,
            "roles": list(cfg.train_roles), "loss": dict(cfg.loss), "phase": cfg.phase,
            "budget": cfg.budget, "freeze": cfg.trainer.freeze_encoder_epochs}


def test_recipes_follow_the_paper_and_the_scale_keeps_their_logic():
    smoke = {r: compose("train", [f"recipe={r}", "scale=smoke"]) for r in RECIPES}
    paper = {r: compose("train", [f"recipe={r}"]) for r in RECIPES}
    for r in RECIPES:
        assert _logic(smoke[r]) == _logic(paper[r]), r
    assert smoke["v3"].model.backbone == "mobilenetv3_small_100"
    assert all(smoke[r].model.backbone == "efficientvit_b1" for r in RECIPES[1:])
    assert smoke["v3"].aug.rotate_p == 0 and smoke["v4"].aug.rotate_p == 0
    assert all(smoke[r].aug.rotate_deg == 10.0 and smoke[r].aug.rotate_p > 0
               for r in RECIPES[2:])
    assert {r: paper[r].init_from for r in RECIPES} == {
        "v3": None, "v4": None, "v5": None, "v6_pretrain": None, "v6": "v6_pretrain",
        "v7": "v5", "v8": "v5", "v9": "v6", "v9_route": "v6"}
    assert list(paper["v9_route"].train_roles) == ["route"]
    assert paper["v9_route"].budget == "route" and paper["v9_route"].trainer.max_epochs == 50
    assert list(paper["v6_pretrain"].train_roles) == ["pretrain"]
    assert list(paper["v8"].train_roles) == ["general", "corridor"]
    assert list(paper["v7"].train_roles) == list(paper["v9"].train_roles) == ["corridor"]
    # the paper's budgets: 200 epochs at batch 16, corridor fine-tuning 50 at batch 128
    assert (paper["v5"].trainer.max_epochs, paper["v5"].dataset.loader.batch_size) == (200, 16)
    assert (paper["v7"].trainer.max_epochs, paper["v7"].dataset.loader.batch_size) == (50, 128)
    assert list(paper["v5"].dataset.size) == [240, 320]
    assert list(smoke["v5"].dataset.size) == [64, 96] and smoke["v5"].trainer.max_steps == 3


def test_the_graph_is_ordered_and_checked(tmp_path):
    g = load_graph("ablation")
    order = g.order()
    assert set(order) == set(PHASES)
    for name, ph in g.phases.items():
        assert all(order.index(d) < order.index(name) for d in ph.after)
    assert g.downstream("v5") == {"v5", "v7", "v8"}
    assert g.downstream("v6_pretrain") == {"v6_pretrain", "v6", "v9", "route"}

    def graph(phases) -> str:
        p = tmp_path / f"g{len(list(tmp_path.iterdir()))}.yaml"
        p.write_text(yaml.safe_dump({"phases": phases}))
        return str(p)

    with pytest.raises(ConfigError, match="cycle"):
        load_graph(graph({"a": {"recipe": "v3", "after": ["b"]},
                          "b": {"recipe": "v4", "after": ["a"]}})).order()
    with pytest.raises(ConfigError, match="unknown phases"):
        load_graph(graph({"a": {"recipe": "v3", "after": ["zz"]}}))
    with pytest.raises(ConfigError, match="recipe 'nope' not found"):
        load_graph(graph({"a": {"recipe": "nope"}}))
    # a warm start from a phase that is not a dependency would train on stale weights
    with pytest.raises(ConfigError, match="list it in phases.v7.after"):
        plan(load_graph(graph({"v5": {"recipe": "v5"}, "v7": {"recipe": "v7"}})),
             ["scale=smoke", f"runs_root={tmp_path}"], "x")


def test_roles_render_once_and_point_at_real_data(tmp_path, tiny_store):
    cfg = compose("train", ["scale=smoke", f"data_root={tmp_path}/data",
                            "synthetic.frames=4", f"roles.general.path={tiny_store}"])
    assert role_paths(cfg, "general") == [str(tiny_store)]
    bad = compose("train", [f"roles.general.path={tmp_path}/missing"])
    with pytest.raises(ConfigError, match="not a frame store"):
        role_paths(bad, "general")
    with pytest.raises(ConfigError, match="no such data role"):
        role_paths(cfg, "nyu")
    paths = role_paths(cfg, "corridor", progress=False)
    assert [Path(p).name.split("-")[0] for p in paths] == ["corridor", "glass_corridor"]
    stamp = (Path(paths[0]) / "dataset.yaml").stat().st_mtime_ns
    assert role_paths(cfg, "corridor", progress=False) == paths  # reused, not rendered again
    assert (Path(paths[0]) / "dataset.yaml").stat().st_mtime_ns == stamp
    (Path(paths[0]) / "stats.json").unlink()  # an interrupted render is rendered again
    role_paths(cfg, "corridor", progress=False)
    assert (Path(paths[0]) / "stats.json").is_file()
    mix = roles_dataset(cfg, ["general", "corridor"], render=False)
    assert [m["weight"] for m in mix["mix"]] == [1.0, 0.5, 0.5]
    other = compose("train", ["scale=smoke", f"data_root={tmp_path}/data", "synthetic.frames=6"])
    assert role_paths(other, "corridor", render=False) != paths  # another config, another store


def _ablate(root: Path, *extra: str) -> int:
    return main(["ablate", "scale=smoke", f"runs_root={root}/runs", f"data_root={root}/data",
                 "trainer.progress=false", *extra])


@pytest.fixture(scope="module")
def smoke_ablation(tmp_path_factory):
    root = tmp_path_factory.mktemp("ablate")
    assert _ablate(root) == 0
    return root


def test_smoke_ablation_runs_the_whole_graph_and_reports_both_tables(smoke_ablation):
    exp = smoke_ablation / "runs" / "ablation"
    rep = json.loads((exp / "report.json").read_text())
    assert set(rep["phases"]) == set(PHASES)
    for name, p in rep["phases"].items():
        assert set(p["eval"]) == {"general", "pretrain", "corridor", "dynamic", "route"}, name
        assert json.loads((exp / name / "phase.json").read_text())["status"] == "done"
        gen = p["eval"]["general"]
        assert gen["depth"]["rmse"] > 0 and gen["miou"] is not None
        assert (exp / name / "eval" / "corridor" / "worst_frames.png").is_file()
    assert rep["teacher"]["general"]["depth"]["rmse"] < rep["phases"]["v3"]["eval"][
        "general"]["depth"]["rmse"]  # the teacher is far better than a 3-step student
    text = (exp / "report.md").read_text()
    assert "## Student distillation ablation" in text and "## Near-range depth accuracy" in text
    for name in PHASES:
        if name != "v6_pretrain":
            assert f"| {name.upper()} |" in text
    assert "| Teacher |" in text and "Corridor FT from V6 (V9)" in text
    assert (exp / "report_metrics.png").is_file() and (exp / "report_near_range.png").is_file()
    # warm starts came from the right checkpoints
    v9 = json.loads((exp / "v9" / "metrics.json").read_text())
    assert v9["init_from"]["path"].endswith("v6/checkpoints/best.pt")


def test_a_rerun_skips_finished_phases_and_an_edit_reruns_only_its_dependents(
        smoke_ablation, tmp_path, capsys):
    exp = smoke_ablation / "runs" / "ablation"
    before = (exp / "report.json").read_text()
    assert _ablate(smoke_ablation) == 0
    out, err = capsys.readouterr()
    assert "== " not in out + err  # nothing trained again
    assert json.loads((exp / "report.json").read_text())["phases"] == json.loads(before)["phases"]
    # an edited V5 (here: one more override on that phase) re-runs V5, V7 and V8 only
    g = yaml.safe_load(Path(load_graph("ablation").path).read_text())
    g["phases"]["v5"]["overrides"] = ["loss.lambda_smooth=0.2"]
    (tmp_path / "edited.yaml").write_text(yaml.safe_dump(g))
    steps = plan(load_graph(str(tmp_path / "edited.yaml")),
                 ["scale=smoke", f"runs_root={smoke_ablation}/runs",
                  f"data_root={smoke_ablation}/data"], "ablation")
    actions = {s.phase.name: s.action for s in steps}
    assert {n for n, a in actions.items() if a != "skip"} == {"v5", "v7", "v8"}
    assert actions["v5"] == "rerun" and "loss.lambda_smooth" in {
        s.phase.name: s.reason for s in steps}["v5"]
    # --only needs its inputs finished with their current config
    with pytest.raises(ConfigError, match="v7 needs v5"):
        plan(load_graph(str(tmp_path / "edited.yaml")),
             ["scale=smoke", f"runs_root={smoke_ablation}/runs",
              f"data_root={smoke_ablation}/data"], "ablation", only=["v7"])
    assert main(["ablate", "scale=smoke", f"runs_root={smoke_ablation}/runs",
                 f"data_root={smoke_ablation}/data", "--dry-run", "--only", "v7,v8"]) == 0
    assert "keep" in capsys.readouterr().out


def test_another_scale_does_not_replace_finished_phases_by_accident(smoke_ablation, capsys):
    """Right after a smoke run, a bare ablate (the paper's scale) would replace every phase:
    the dry run says so loudly, the real run refuses without overwrite=true."""
    where = [f"runs_root={smoke_ablation}/runs", f"data_root={smoke_ablation}/data"]
    assert main(["ablate", *where, "--dry-run"]) == 0
    out, err = capsys.readouterr()
    assert "SCALE DIFFERS" in err and "pass scale=smoke" in err
    assert "scale smoke -> paper" in out
    assert main(["ablate", *where]) == 2
    err = capsys.readouterr().err
    assert "trained at scale smoke" in err and "overwrite=true" in err
    assert main(["ablate", *where, "--dry-run", "overwrite=true"]) == 0
    assert "SCALE DIFFERS" not in capsys.readouterr().err


def _small_graph(path: Path) -> Path:
    path.write_text(yaml.safe_dump({
        # small students keep it quick: V3, and V7's corridor fine-tuning from it
        "phases": {"base": {"recipe": "v3"},
                   "ft": {"recipe": "v7", "after": ["base"],
                          "overrides": ["model=mobilenetv3_small", "init_from=base"]}},
        "eval_roles": ["general", "corridor"], "teacher": False,
        "report": {"main": {"columns": [["General RMSE", "general", "rmse"]]},
                   "near_range": {"role": "corridor", "band": [0.3, 1.0], "phases": ["ft"]}}}))
    return path


def test_a_killed_pipeline_run_again_ends_like_an_uninterrupted_one(tmp_path):
    graph = _small_graph(tmp_path / "small.yaml")
    common = ["scale=smoke", f"graph={graph}", f"runs_root={tmp_path}/runs",
              f"data_root={tmp_path}/data", "trainer.progress=false",
              "trainer.ckpt_every_steps=1"]
    assert main(["ablate", *common, "experiment=straight"]) == 0
    cmd = [sys.executable, "-m", "distill", "ablate", *common, "experiment=killed"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    mark = tmp_path / "runs" / "killed" / "ft" / "checkpoints" / "last.pt"  # mid-training
    deadline = time.time() + 240
    while not mark.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the pipeline ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    status = json.loads((mark.parents[1] / "phase.json").read_text())["status"]
    assert status == "running"
    assert main(["ablate", *common, "experiment=killed"]) == 0
    a = json.loads((tmp_path / "runs" / "straight" / "report.json").read_text())["phases"]
    b = json.loads((tmp_path / "runs" / "killed" / "report.json").read_text())["phases"]
    for name in a:
        for role in a[name]["eval"]:
            for part in ("depth", "near_range"):
                for k, v in a[name]["eval"][role][part].items():
                    w = b[name]["eval"][role][part][k]
                    assert (v is None and w is None) or w == pytest.approx(v, rel=1e-5), \
                        (name, role, part, k)
            assert b[name]["eval"][role]["miou"] == pytest.approx(a[name]["eval"][role]["miou"])
    resumed = json.loads((tmp_path / "runs" / "killed" / "ft" / "metrics.json").read_text())
    assert resumed["resumed_from"].endswith("last.pt")


def test_the_route_specialist_fine_tunes_on_a_recording_after_its_general_phases(tmp_path):
    """recipes/specialist.yaml: V6's general phases, then V9's fine-tuning on the route role,
    here a closed-loop recording (distill sim record=); the warm encoder is not frozen."""
    from distill.sim.closed_loop import run_all

    store = tmp_path / "drive"
    run_all(compose("sim", ["scene.length=2.5", "scene.pillars=[]", "sources=[gt]", "seeds=2",
                            "gif=false", f"out={tmp_path}/sim", f"record={store}",
                            "record_val_fraction=0.5", "rig.width=64", "rig.height=48"]),
            progress=False)
    assert _ablate(tmp_path, "graph=specialist", "experiment=spec",
                   f"roles.route.path={store}") == 0
    exp = tmp_path / "runs" / "spec"
    rep = json.loads((exp / "report.json").read_text())
    assert set(rep["phases"]) == {"v6_pretrain", "v6", "route"}
    assert set(rep["phases"]["route"]["eval"]) == {"route", "general"}
    route = json.loads((exp / "route" / "metrics.json").read_text())
    assert route["init_from"]["path"].endswith("v6/checkpoints/best.pt")
    assert route["encoder"]["init"] == "pretrained" and route["encoder"]["freeze_epochs"] == 0
    v6 = json.loads((exp / "v6" / "metrics.json").read_text())
    assert v6["encoder"]["freeze_epochs"] == 5          # the paper's rule where it applies
    pre = json.loads((exp / "v6_pretrain" / "metrics.json").read_text())
    assert pre["encoder"] == {"init": "random", "source": None, "freeze_epochs": 0,
                              "lr_mult": 1.0}
    assert "| ROUTE |" in (exp / "report.md").read_text()


def test_a_role_or_budget_no_phase_uses_leaves_the_fingerprints_alone(tmp_path):
    """A role that no phase trains or is evaluated on changes no fingerprint; a role every
    phase is evaluated on changes all of them (their metrics depend on it); a budget only
    one phase uses changes that phase only."""
    base = ["scale=smoke", f"runs_root={tmp_path}/runs"]
    moved = [*base, f"roles.route.path={tmp_path}/drive"]

    def fps(graph, overrides):
        return {s.phase.name: s.fingerprint for s in plan(load_graph(graph), overrides, "x")}

    main = fps("ablation", base)
    assert fps("ablation", [*base, f"+roles.spare.path={tmp_path}/s"]) == main
    main_moved = fps("ablation", moved)
    assert all(main_moved[name] != fp for name, fp in main.items())   # eval_roles has route
    a, b = fps("specialist", base), fps("specialist", moved)
    assert a["route"] != b["route"]      # the specialist evaluates every phase on route, too
    c = fps("specialist", [*base, f"roles.corridor.path={tmp_path}/c"])
    assert c == a                        # the corridor role is not in this graph
    # a budget only the route phase uses changes the route phase only
    d = fps("specialist", [*base, "scale.budgets.route.max_steps=7"])
    assert d["v6"] == a["v6"] and d["route"] != a["route"]
    e = fps("ablation", [*base, "scale.budgets.route.max_steps=7"])
    assert {k for k in main if e[k] != main[k]} == {"route"}


def test_report_bars_have_units_and_say_n_a():
    """The report's panels: units on the axis, a value on every bar, n/a where a phase has
    none, and a delta1 axis that shows the spread near 1 instead of full bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from distill.eval.report import UNITS, _bars

    fig, (a, b) = plt.subplots(1, 2)
    line = _bars(a, ["V3", "V4"], [None, 1.25], "#4878a8", 0.2, UNITS["rmse"], "RMSE")
    assert a.get_ylabel() == "RMSE (m)" and line is not None
    assert [t.get_text() for t in a.texts] == ["n/a", "1.25"]
    _bars(b, ["V3", "V4"], [0.93, 0.97], "#55a868", None, UNITS["delta1"], "delta1")
    assert b.get_ylim()[0] > 0.8
    plt.close(fig)
