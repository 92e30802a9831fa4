"""Closed-loop corridor navigation: the robot model, the MPPI costs and whole episodes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from distill.cli.main import main
from distill.config import compose
from distill.runtime.costmap import INSCRIBED, LETHAL
from distill.sim.closed_loop import run_all
from distill.sim.controller import Controller, MppiConfig
from distill.sim.episode import EpisodeConfig, route
from distill.sim.robot import RobotConfig, step
from distill.sim.sources import DepthSource

# a 4 m corridor with one pillar leaving a 0.65 m gap off the centre line: the centre line
# collides (by 1-3 cm: a pillar 0.45 m out left a path planned a cell off the line clear of
# it), the gap is passable for the 0.4 m footprint
SHORT = ["scene.length=4.0", "scene.pillars=[[2.0,1,0.55,0.4]]", "episode.timeout_s=20",
         "rig.width=128", "rig.height=96"]


def test_robot_respects_velocity_and_acceleration_limits():
    cfg = RobotConfig(v_max=0.6, w_max=1.0, a_max=1.0, alpha_max=2.0)
    s = np.zeros(5)
    s1 = step(s, np.array([5.0, -5.0]), 0.1, cfg)
    assert s1[3] == pytest.approx(0.1) and s1[4] == pytest.approx(-0.2)   # accel-limited
    for _ in range(30):
        s = step(s, np.array([5.0, 5.0]), 0.1, cfg)
    assert s[3] == pytest.approx(0.6) and s[4] == pytest.approx(1.0)      # velocity-limited
    assert -np.pi <= s[2] <= np.pi
    # the controller's batched torch rollouts use the same model
    t = step(torch.zeros(3, 5, dtype=torch.float64), torch.tensor([[5.0, -5.0]] * 3,
                                                                   dtype=torch.float64), 0.1, cfg)
    np.testing.assert_allclose(t[0].numpy(), s1)


def test_mppi_costs_read_the_costmap_and_the_path():
    ctrl = Controller(RobotConfig(), MppiConfig(samples=8, horizon=3), 0.1, (4.0, 0.0),
                      np.array([[0.0, 0.0], [4.0, 0.0]]))
    costs = np.zeros((20, 20), np.uint8)
    costs[10, 12], costs[10, 13], costs[10, 14] = LETHAL, INSCRIBED, 126
    ctrl.set_costmap(costs, (-0.5, -0.5), 0.05)                # cell (r, c) centre at
    xy = torch.tensor([[0.125, 0.025], [0.175, 0.025], [0.225, 0.025], [0.0, 0.0],
                       [5.0, 5.0]])                            # -0.475 + 0.05 (c, r)
    c = ctrl.obstacle_cost(xy)
    cfg = ctrl.cfg
    assert c[0] == c[1] == cfg.collision_cost                  # lethal and inscribed
    assert c[2] == pytest.approx(cfg.w_obstacle * 126 / 252)   # inflated
    assert c[3] == 0 and c[4] == 0                             # free; outside the window
    costs[10, 12] = 255                                        # unknown (track_unknown)
    ctrl.set_costmap(costs, (-0.5, -0.5), 0.05)
    assert ctrl.obstacle_cost(xy[:1])[0] == cfg.unknown_cost
    d = ctrl.path_distance(torch.tensor([[1.0, 0.3], [-1.0, 0.0], [5.0, -0.4]]))
    np.testing.assert_allclose(d.numpy(), [0.3, 1.0, np.hypot(1.0, 0.4)], rtol=1e-6)


def test_ground_truth_reaches_the_goal_and_a_blind_robot_collides(tmp_path):
    # starting on the centre line, where the pillar blocks the footprint: a blind robot that
    # merely follows the path hits it (with start noise it may slip past by a few cm)
    cfg = compose("sim", [*SHORT, "sources=[gt,blind]", "seeds=2", f"out={tmp_path}",
                          "episode.pose_noise=[0.0,0.0,0.05]"])
    res = run_all(cfg, progress=False)
    gt, blind = res["summary"]["source / gt"], res["summary"]["source / blind"]
    assert gt["success"] == 2 and gt["collisions"] == 0 and gt["min_clearance_m"] > 0
    assert 3.3 < gt["path_m"]["mean"] < 4.5 and gt["ttg_s"]["mean"] > 3.7 / 0.6
    assert blind["success"] == 0 and blind["collisions"] == 2
    assert blind["failures"] == {"collision": 2} and blind["min_clearance_m"] < 0
    assert blind["causes"] == {"collision: wall": 2}    # the pillar
    # no silent zero: the blind source's zeros are named (below calibration.eps), gt's not
    assert blind["learned_health"]["below_eps"] == blind["learned_health"]["frames"] > 0
    assert len(res["warnings"]) == 1 and res["warnings"][0].startswith(
        "source / blind: no learned pixels in") and "calibration.eps" in res["warnings"][0]
    assert gt["learned_health"]["frames_without_learned"] == 0
    saved = json.loads((tmp_path / "sim.json").read_text())
    assert [e["outcome"] for e in saved["episodes"]] == ["success", "success",
                                                         "collision", "collision"]
    # the same start for every source: the seed sets it
    assert saved["episodes"][0]["start_pose"] == saved["episodes"][2]["start_pose"]
    assert "| source | Ground truth | 2/2 |" in (tmp_path / "table.md").read_text()
    from PIL import Image

    gif = Image.open(tmp_path / "episode.gif")
    # the 120-cell window at 4 px a cell, a title strip above and the legend below
    assert gif.n_frames > 10 and gif.size == (480, 22 + 480 + 42)
    png = np.asarray(Image.open(tmp_path / "episode.png").convert("RGB"))
    assert (png[:22] > 200).any() and (png[-42:] == (230, 60, 230)).all(-1).any()  # title, legend


@pytest.mark.parametrize("clears", [True, False])
def test_a_blocked_corridor_ends_stuck_after_the_recoveries(tmp_path, monkeypatch, clears):
    from distill.runtime.pipeline import FusionPipeline

    calls = []
    real = FusionPipeline.clear_costmap
    monkeypatch.setattr(FusionPipeline, "clear_costmap",
                        lambda self: (calls.append(1), real(self)))
    cfg = compose("sim", [*SHORT, "scene.pillars=[[2.0,1,1.15,0.4]]", "sources=[gt]",
                          "seeds=1", "gif=false", "episode.stuck_window_s=2.0",
                          "episode.max_recoveries=1", f"out={tmp_path}",
                          f"episode.recovery_clears_costmap={str(clears).lower()}"])
    e = run_all(cfg, progress=False)["episodes"][0]
    # the wall is real: cleared, it is seen again, and the robot stays stuck
    assert e["outcome"] == "stuck" and e["recoveries"] == 1 and e["collisions"] == 0
    assert len(calls) == (1 if clears else 0)   # Nav2's recovery clears the costmap first


def test_the_student_source_runs_its_bundle(tmp_path, capsys, far_student):
    with pytest.raises(ValueError, match="bundle=export"):
        DepthSource("student")
    with pytest.raises(ValueError, match="not one of"):
        DepthSource("lidar")
    # a "student" that sees nothing (constant 20 m, beyond learned_max; a metric model's
    # bounded calibration cannot pull it in): it must collide like the blind source from the
    # blind test's start, and its inference time is counted
    b = far_student
    assert main(["sim", *SHORT, "sources=[student]", f"bundle={b}", "seeds=1", "gif=false",
                 "episode.pose_noise=[0.0,0.0,0.05]", f"out={tmp_path}/o"]) == 0
    out = capsys.readouterr().out
    assert "| source | Student (ONNX Runtime) | 0/1 |" in out and "collision: wall 1" in out
    e = json.loads((tmp_path / "o" / "sim.json").read_text())["episodes"][0]
    assert e["ms_per_step"]["inference"] > 0
    assert main(["sim", "sources=[student]", "seeds=1"]) == 2     # no bundle: a clear error


def test_the_route_follows_the_scene_path_and_a_bad_start_is_named(tmp_path):
    open_path = np.array([[0.0, 0.0], [2.0, 2.0], [4.0, 2.0]])
    start, heading, goal, glob = route(open_path, False, EpisodeConfig())
    assert start.tolist() == [0, 0] and heading == pytest.approx(np.pi / 4)
    assert goal.tolist() == [4, 2] and len(glob) == 3
    loop = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]])
    _, _, goal, glob = route(loop, True, EpisodeConfig())
    assert goal.tolist() == [3, 3] and glob[-1].tolist() == [3, 3]   # farthest vertex
    _, _, goal, glob = route(loop, True, EpisodeConfig(start=(1.0, 0.0), goal=(2.0, 2.0)))
    assert goal.tolist() == [2, 2] and glob.tolist() == [[1, 0], [2, 2]]
    with pytest.raises(ValueError, match="stuck_window_s"):
        EpisodeConfig(stuck_window_s=0)
    # a start inside the pillar is refused with the place named
    cfg = compose("sim", [*SHORT, "sources=[gt]", "seeds=1", "gif=false",
                          "episode.start=[2.0,0.4]", "episode.pose_noise=[0,0,0]",
                          f"out={tmp_path}"])
    with pytest.raises(ValueError, match=r"start \(2.00, 0.40\) overlaps"):
        run_all(cfg, progress=False)


def test_the_costmap_takes_the_robot_footprint_and_runtime_values(capsys):
    """sim composes conf/runtime/ like distill run: config=<name> over runtime.* (validity,
    cloud, costmap), safeguards.* and calibration.*; the robot sets the inscribed and
    footprint radii. The old spelling runtime=<name> is refused with the new one."""
    from distill.config import runtime_base
    from distill.sim.closed_loop import pipeline_config

    def built(*over):
        cfg = compose("sim", list(over))
        return pipeline_config(str(cfg.config), float(cfg.robot.radius),
                               runtime_base(cfg, "sim"))

    src = built("robot.radius=0.3")
    cm = src.costmap
    assert cm.inscribed_radius == cm.footprint_radius == 0.3 and cm.inflation_radius >= 0.3
    assert not src.use_lidar and not src.use_tof and src.use_learned
    ld = built("config=L+D", "runtime.costmap.inflation_radius=0.4", "runtime.cloud.stride=3",
               "runtime.validity.tau=0.6", "safeguards.floor_margin=0.2",
               "calibration.metric_policy=none")
    assert ld.use_lidar and ld.costmap.inflation_radius == 0.4 and ld.cloud.stride == 3
    assert ld.validity.tau == 0.6 and ld.safeguards.floor_margin == 0.2
    assert ld.calibration.metric_policy == "none"
    small = built("config=L+D", "runtime.costmap.inscribed_radius=0.1",
                  "runtime.costmap.inflation_radius=0.15").costmap
    assert small.inscribed_radius == small.inflation_radius == 0.2   # robot.radius 0.2
    with pytest.raises(ValueError, match="runtime configuration 'L\\+X'"):
        built("config=L+X")
    assert main(["sim", "runtime=L+D"]) == 2
    assert "config=L+D" in capsys.readouterr().err


def test_episodes_recorded_as_a_frame_store_train_a_student(tmp_path):
    """record= writes every control step of every episode (a route recording): a frame store
    with one sequence per episode, its truth, and the last episode held out as val."""
    from distill.data.dataset import FrameDataset
    from distill.data.framestore import FrameRef, FrameStore, FrameStoreError

    store = tmp_path / "route"
    cfg = compose("sim", [*SHORT, "scene.length=2.5", "scene.pillars=[]", "sources=[gt]",
                          "seeds=2", "gif=false", f"out={tmp_path}/o", f"record={store}",
                          "record_val_fraction=0.5", "rig.width=64", "rig.height=48"])
    res = run_all(cfg, progress=False)
    steps = [e["steps"] for e in res["episodes"]]
    assert res["record"] == {"store": str(store), "frames": sum(steps), "episodes": 2}
    fs = FrameStore(store)
    assert fs.sequences == ["gt_seed0000", "gt_seed0001"]
    assert fs.meta.splits == {"train": ["gt_seed0000"], "val": ["gt_seed0001"]}
    assert fs.meta.fps == pytest.approx(10.0) and fs.meta.teacher_kind == "relative_depth"
    infos = fs.frame_infos("gt_seed0000")
    assert len(infos) == steps[0] and infos[1].stamp_ns == 100_000_000
    fr = fs.read(FrameRef("gt_seed0000", infos[5].index))
    assert fr.pose is not None and fr.pose[0] > -1.0 and fr.gt.shape == (48, 64)
    assert (store / "gt_seed0001" / "map.yaml").is_file()
    item = FrameDataset(store, split="val", size=(48, 64))[0]   # hybrid targets build
    assert item["target_mask"].any()
    with pytest.raises(FrameStoreError, match="record_overwrite=true"):
        run_all(cfg, progress=False)
