"""`distill run`: the runtime over a synthetic frame store, with truth columns."""

from __future__ import annotations

import json

import numpy as np
import pytest

from distill.cli.main import main
from distill.config import compose
from distill.core.errors import InputError
from distill.data.synthetic.generate import generate, job_from_config
from distill.eval.replay import LabelBackend, StoreSource, replay, table


@pytest.fixture(scope="module")
def glass(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay") / "glass"
    generate(job_from_config(compose("synth", [
        f"out={root}", "scene=glass_corridor", "frames=30", "sequence_length=30", "seed=2",
        "rig.width=160", "rig.height=120", "workers=0"])), progress=False)
    return root


def test_learned_depth_adds_coverage_over_lidar_and_truth_says_how_much_is_real(glass,
                                                                               tmp_path):
    res = replay(StoreSource(glass), ["L", "L+S", "L+D"], LabelBackend("relative_depth"),
                 out=tmp_path)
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
    # where false obstacles come from: LiDAR alone has no learned ones; with learned depth
    # the false cells split into sensor, fill and hallucination and add up to the false
    # lethal cells (occupied x (1 - precision), both averaged per frame)
    fl, fd = c["L"]["false_positives"], c["L+D"]["false_positives"]
    assert fl["fp_fill"] == fl["fp_hallucination"] == 0 and fl["fp_sensor"] > 0
    assert fd["fp_fill"] + fd["fp_hallucination"] > 0
    total = fd["fp_sensor"] + fd["fp_fill"] + fd["fp_hallucination"]
    assert total == pytest.approx(c["L+D"]["occupied_mean"] * (1 - c["L+D"]["precision"]),
                                  rel=0.25)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["configs"]) == {"L", "L+S", "L+D"}
    assert "| L+D |" in (tmp_path / "table.md").read_text()
    from PIL import Image

    gif = Image.open(tmp_path / "costmap_overlay.gif")
    assert gif.n_frames > 1
    png = np.asarray(Image.open(tmp_path / "costmap_overlay.png").convert("RGB"))
    # one panel per configuration side by side (120-cell windows at 3 px, 4 px gaps), with
    # a header and a legend row
    assert png.shape[1] == 3 * 360 + 2 * 4 and png.shape[0] == 34 + 360 + 40
    learned = (png == (60, 140, 255)).all(-1)
    assert learned[:, 2 * 364:].any() and not learned[34:394, :2 * 364].any()   # L+D only
    assert (png[34:394, :360] == (255, 255, 255)).all(-1).any()   # the LiDAR's own cells
    assert (png[34:394] == (150, 30, 30)).all(-1).any()           # truth it did not mark
    assert (png[394:] == (60, 140, 255)).all(-1).any()            # ... and the legend


def test_run_command_and_its_errors(glass, tmp_path, capsys):
    assert main(["run", f"store={glass}", "configs=[L,L+S]", "backend.kind=none",
                 f"out={tmp_path}/o", "max_frames=5"]) == 0
    assert "| L+S |" in capsys.readouterr().out
    assert main(["run", f"store={glass}", "configs=[L,L+D]", "backend.kind=none"]) == 2
    assert main(["run", f"store={glass}", "configs=[L,X]", f"out={tmp_path}/x"]) == 2


def test_the_bag_opens_with_rosbags_and_holds_the_costmaps(glass, tmp_path):
    from rosbags.highlevel import AnyReader

    from distill.runtime.costmap import to_occupancy_grid

    res = replay(StoreSource(glass, max_frames=4), ["L", "L+D"],
                 LabelBackend("relative_depth"), out=tmp_path, bag=True)
    assert res["frames"] == 4
    with AnyReader([tmp_path / "replay_bag"]) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert set(topics) == {"/l/obstacles", "/l/clearing", "/l/kept", "/l/costmap",
                               "/l_d/fused_depth", "/l_d/obstacles", "/l_d/clearing",
                               "/l_d/kept", "/l_d/costmap", "/tf", "/tf_static", "/scan"}
        assert topics["/l_d/costmap"].msgtype == "nav_msgs/msg/OccupancyGrid"
        grids = [reader.deserialize(raw, c.msgtype)
                 for c, _, raw in reader.messages(connections=[topics["/l_d/costmap"]])]
        depth = [reader.deserialize(raw, c.msgtype)
                 for c, _, raw in reader.messages(connections=[topics["/l_d/fused_depth"]])]
        clouds = [reader.deserialize(raw, c.msgtype)
                  for c, _, raw in reader.messages(connections=[topics["/l_d/obstacles"]])]
    assert len(grids) == len(depth) == len(clouds) == 4
    g = grids[-1]
    assert (g.info.width, g.info.height) == (120, 120)
    assert g.info.resolution == pytest.approx(0.05)  # float32 in the message
    data = np.asarray(g.data, np.int8)
    assert set(np.unique(data)) <= set(range(-1, 101)) and (data == 100).any()
    assert depth[-1].encoding == "32FC1" and depth[-1].width == 160
    img = np.frombuffer(bytes(depth[-1].data), "<f4").reshape(120, 160)
    assert np.isnan(img).any() and np.nanmax(img) > 0.5
    assert clouds[-1].point_step == 12 and clouds[-1].width * 12 == len(clouds[-1].data)
    assert to_occupancy_grid(np.array([[254, 0]], np.uint8)).tolist() == [[100, 0]]


def test_the_live_synthetic_world_side_by_side(tmp_path, capsys):
    assert main(["run", "synthetic.scenes=[corridor,lobby]", "synthetic.frames=6",
                 "synthetic.size=[96,128]", f"out={tmp_path}"]) == 0
    text = (tmp_path / "side_by_side.md").read_text()
    assert "corridor: occupied" in text and "lobby: precision" in text and "| L+D |" in text
    m = json.loads((tmp_path / "lobby" / "metrics.json").read_text())
    assert m["frames"] == 6 and m["truth"] and m["source"].startswith("synthetic lobby")
    assert main(["run"]) == 2    # neither a store nor scenes


def _store_as_bag(store_root, bag_path):
    """The store's first sequence as a ROS 2 mcap bag: rgb8, depth and confidence 32FC1,
    camera_info, LaserScan and Odometry, every message stamped with the frame's stamp."""
    from test_convert_rosbag import Msgs, write_bag

    from distill.data.framestore import FrameRef, FrameStore

    store = FrameStore(store_root)
    meta, seq = store.meta, store.sequences[0]
    m, lid = Msgs(), meta.lidar
    entries = []
    for info in store.frame_infos(seq):
        fr = store.read(FrameRef(seq, info.index), ("rgb", "tof", "conf", "scan"))
        t = fr.stamp_ns * 1e-9
        h, w = fr.tof.shape
        info_msg = m.camera_info(t, w, h)
        info_msg.k[:] = np.asarray(meta.camera.K, np.float64).reshape(-1)
        scan = m.scan(t, fr.scan)
        scan.angle_min, scan.angle_max = lid.angle_min, lid.angle_max
        scan.angle_increment, scan.range_min, scan.range_max = (
            lid.angle_increment, lid.range_min, lid.range_max)
        entries += [("/rgb", m.image(t, fr.rgb, "rgb8")),
                    ("/tof/depth", m.image(t, fr.tof.astype(np.float32), "32FC1")),
                    ("/tof/conf", m.image(t, fr.conf.astype(np.float32), "32FC1")),
                    ("/rgb/camera_info", info_msg), ("/scan", scan),
                    ("/odom", m.odom(t, *fr.pose))]
    write_bag(bag_path, m, entries, storage="mcap")
    return meta


def test_a_ros_bag_replays_directly_like_its_frame_store(glass, tmp_path, capsys):
    meta = _store_as_bag(glass, tmp_path / "glass_bag")
    rig = [f"rosbag.T_base_camera={np.asarray(meta.T_base_camera).tolist()}",
           f"rosbag.T_base_lidar={np.asarray(meta.lidar.T_base_lidar).tolist()}"]
    topics = ["rosbag.topics.rgb=/rgb", "rosbag.topics.depth=/tof/depth",
              "rosbag.topics.confidence=/tof/conf", "rosbag.topics.camera_info=/rgb/camera_info",
              "rosbag.topics.scan=/scan", "rosbag.topics.odom=/odom"]
    common = ["configs=[L,L+S]", "backend.kind=none", "max_frames=12"]
    assert main(["run", f"rosbag.bag={tmp_path / 'glass_bag'}", *topics, *rig, *common,
                 f"out={tmp_path}/bag"]) == 0
    assert main(["run", f"store={glass}", *common, f"out={tmp_path}/store"]) == 0
    from_bag = json.loads((tmp_path / "bag" / "metrics.json").read_text())
    from_store = json.loads((tmp_path / "store" / "metrics.json").read_text())
    assert from_bag["frames"] == from_store["frames"] == 12
    assert from_bag["truth"] is False                 # a bag carries no truth
    for c in ("L", "L+S"):
        a, b = from_bag["configs"][c], from_store["configs"][c]
        for k in ("occupied_mean", "occupied_std", "jitter", "iou_ref"):
            assert a[k] == pytest.approx(b[k], rel=1e-6, abs=1e-9), (c, k)
    assert from_bag["configs"]["L+S"]["occupied_mean"] > from_bag["configs"]["L"]["occupied_mean"]
    # the topic mapping is required, and named
    assert main(["run", f"rosbag.bag={tmp_path / 'glass_bag'}", *common]) == 2
    assert "rosbag.topics.rgb" in capsys.readouterr().err


def test_a_live_synthetic_replay_can_start_later_in_the_trajectory():
    from distill.eval.replay import SyntheticSource

    src = SyntheticSource("corridor", frames=2, start=45, size=(48, 64))
    stamps = [f.stamp_s for f, _, _ in src.frames()]
    assert stamps == pytest.approx([45 / 30, 46 / 30])
    with pytest.raises(ValueError, match="start >= 0"):
        SyntheticSource("corridor", frames=2, start=-1)


def test_truth_metrics_count_what_the_sensors_could_see(glass):
    res = replay(StoreSource(glass, max_frames=10), ["L", "L+S", "L+D"],
                 LabelBackend("relative_depth"))
    assert res["truth_mode"] == "opaque" and "degraded" in res["truth_note"]
    assert res["truth_counts"] == {"frames_without_true_depth": 0, "frames_without_labels": 0}
    for c, s in res["configs"].items():
        for k in ("precision", "precision_1cell", "recall_observable",
                  "recall_observable_vs_ref", "recall_seen", "recall_seen_vs_ref", "recall",
                  "jitter", "jitter_motion", "flicker",
                  "false_cells", "false_by_source", "false_by_class", "false_by_cause"):
            assert s[k] is not None, (c, k)
        assert s["recall_observable"] >= s["recall"], c
        assert s["precision_1cell"] >= s["precision"], c
        assert s["jitter"] == pytest.approx(s["jitter_motion"] + s["flicker"]), c
        assert s["jitter_other"] == 0.0, c
        for g in ("false_by_source", "false_by_class", "false_by_cause"):
            assert sum(s[g].values()) == pytest.approx(s["false_cells"]), (c, g)
        assert sum(s["persisted_by_source"].values()) == \
            pytest.approx(s["false_by_source"]["persisted"]), c
        assert s["recall_seen"] >= s["recall"], c
    c = res["configs"]
    # one denominator for all; a configuration with both sensors has them as its own
    assert c["L"]["seen_cells"] == c["L+S"]["seen_cells"] == c["L+D"]["seen_cells"]
    assert c["L+D"]["recall_seen"] == pytest.approx(c["L+D"]["recall_observable"])
    assert c["L"]["recall_observable_vs_ref"] == 1.0
    assert c["L"]["false_by_source"]["learned"] == 0 == c["L+S"]["false_by_source"]["learned"]
    assert c["L+D"]["false_by_source"]["learned"] > 0
    # LiDAR cells, and persisted cells the LiDAR marked last, have the class lidar
    assert c["L+D"]["false_by_class"]["lidar"] == pytest.approx(
        c["L+D"]["false_by_source"]["lidar"] + c["L+D"]["persisted_by_source"]["lidar"])
    assert c["L+D"]["persisted_by_source"]["learned"] > 0
    assert table(res).count("| L+D |") == 2         # the scores and the false cells


def test_frames_held_in_memory_replay_like_the_live_world():
    from distill.eval.replay import FrameListSource, SyntheticSource

    live = SyntheticSource("glass_corridor", frames=3, seed=3, size=(48, 64))
    held = FrameListSource.of(live)
    assert len(held) == 3 and held.name == live.name and held.scene_truth is live.scene_truth
    configs = ["L", "L+D"]
    want = replay(live, configs, LabelBackend(live.teacher_kind))
    for _ in range(2):                   # replaying does not change the held frames
        got = replay(held, configs, LabelBackend(held.teacher_kind))
        for c in configs:
            for k in ("occupied_mean", "precision", "recall_seen", "false_cells", "jitter"):
                assert got["configs"][c][k] == want["configs"][c][k], (c, k)


def test_every_runtime_value_is_overridable_from_the_command_line(capsys):
    """runtime.* composes into every named configuration (a configuration's own file wins
    where it sets the value), values are typed, and misspelt keys or impossible settings are
    refused with the field named."""
    from distill.config import ConfigError, runtime_base
    from distill.runtime.pipeline import named_config

    base = runtime_base(compose("run", ["runtime.costmap.inflation_radius=0.4",
                                        "runtime.validity.tau=0.6", "runtime.cloud.stride=2",
                                        "runtime.learned_max=6.0"]), "run")
    ld = named_config("L+D", base)
    assert ld.costmap.inflation_radius == 0.4 and ld.validity.tau == 0.6
    assert ld.cloud.stride == 2 and ld.learned_max == 6.0 and ld.use_learned
    assert named_config("Base", base).costmap.inflation_radius == 0.09   # the file's own
    assert named_config("L+D").costmap.inflation_radius == 0.55          # Nav2's default
    with pytest.raises(Exception, match="inflation_radiu"):
        compose("run", ["runtime.costmap.inflation_radiu=0.4"])
    with pytest.raises(Exception, match="inflation_radius"):
        compose("run", ["runtime.costmap.inflation_radius=abc"])
    with pytest.raises(ConfigError, match="run.runtime: .*inscribed_radius"):
        runtime_base(compose("run", ["runtime.costmap.inflation_radius=0.1"]), "run")
    assert main(["run", "runtime.costmap.inflation_radius=0.1"]) == 2
    assert "inscribed_radius" in capsys.readouterr().err


def test_a_store_without_a_lidar_block_is_refused_for_lidar_configs(tmp_path, capsys):
    """Scans without beam angles cannot be replayed: configurations with the LiDAR are
    refused with the reason, those without it run; an empty reference gives no per cent."""
    from conftest import frame_arrays, make_meta

    from distill.data.framestore import FrameStoreWriter
    from distill.eval.replay import _pct, _pct_change

    meta = make_meta()
    meta.lidar = None
    store = tmp_path / "nolidar"
    with FrameStoreWriter(store, meta) as w:
        for i in range(3):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    assert main(["run", f"store={store}", f"out={tmp_path}/o"]) == 2
    err = capsys.readouterr().err
    assert "configs ['L', 'L+S', 'L+D'] use the LiDAR" in err and "no lidar block" in err
    assert main(["run", f"store={store}", "configs=[S,D]", "reference=S",
                 f"out={tmp_path}/o"]) == 0
    assert _pct_change(6.0, 0.0) is None and _pct(None) == "-"
    assert _pct_change(6.0, 4.0) == pytest.approx(50.0)
    assert _pct(12.4) == "+12%"


def test_detector_labels_drive_the_class_aware_configurations(tmp_path, capsys):
    """semantics.kind=sim: the simulated detector's labels (refined on events) reach A5's
    inflation; the cost and trigger rate are reported; a store has no render to detect
    from, which is said in one line."""
    out = tmp_path / "o"
    assert main(["run", "synthetic.scenes=[lobby]", "synthetic.frames=6", "configs=[L,A5]",
                 "semantics.kind=sim", "semantics.refine=true", "progress=false",
                 f"out={out}"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    sem = m["semantics"]
    assert sem["frames"] == 6 and sem["refined"] and 0 <= sem["trigger_rate"] <= 1
    assert sem["ms_detector"] > 0 and sem["detections"] > 0
    assert "semantics:" in capsys.readouterr().out
    assert m["configs"]["A5"]["occupied_mean"] > 0
    assert main(["run", "synthetic.scenes=[lobby]", "semantics.kind=magic"]) == 2
    assert "semantics.kind=magic: one of none, truth, sim, onnx" in capsys.readouterr().err
    assert main(["run", "synthetic.scenes=[lobby]", "semantics.kind=sim",
                 "semantics.trigger.entropy_above=0.5"]) == 2
    assert "entropy_above: a replay has no segmentation entropy" in capsys.readouterr().err


def test_true_labels_and_the_people_table(tmp_path, capsys):
    """semantics.kind=truth: the frames' own labels drive A5, which reports how well its
    costmap knows its people; a source without labels is refused in one line."""
    from dataclasses import replace

    from distill.eval.replay import SyntheticSource, TrueLabels, with_semantics
    from distill.runtime.pipeline import PipelineConfig

    src = SyntheticSource("lobby", 1, 0, size=(60, 80))
    frame = next(src.frames())[0]
    got = with_semantics(frame, TrueLabels(), src, PipelineConfig(), [])
    assert got.class_labels is frame.labels
    with pytest.raises(InputError, match="semantics.kind=truth: .* has no labels"):
        with_semantics(replace(frame, labels=None), TrueLabels(), src, PipelineConfig(), [])
    out = tmp_path / "o"
    assert main(["run", "synthetic.scenes=[lobby]", "synthetic.frames=4", "configs=[L,A5]",
                 "semantics.kind=truth", "synthetic.size=[60,80]", "progress=false",
                 f"out={out}"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["semantics"] == {"kind": "truth"}
    assert set(m["configs"]["A5"]["people"]) == {"precision", "recall", "cells"}
    assert "people" not in m["configs"]["L"]   # not class-aware: no person labels
    assert "person precision" in capsys.readouterr().out


def test_the_runtime_gets_labels_only_from_a_model_unless_truth_is_asked_for():
    from distill.eval.replay import FrameListSource, SyntheticSource
    from distill.runtime.backend import Inference

    held = FrameListSource.of(SyntheticSource("glass_corridor", frames=3, seed=3, size=(48, 64)))
    kind = held.teacher_kind

    class WithHead(LabelBackend):   # the teacher's depth and a segmentation head (all floor)
        def infer(self, rgb):
            return Inference(np.asarray(self.current, np.float32), self.kind,
                             np.zeros(rgb.shape[:2], np.uint8), 0.0)

    robot = replay(held, ["L", "L+D"], LabelBackend(kind))["configs"]
    # no head and no world labels: the label safeguards are skipped and counted
    assert robot["L+D"]["label_source"] == robot["L"]["label_source"] == "none"
    assert robot["L+D"]["counts"]["guard_glass_no_labels"] == 3
    assert "labels_frame" not in robot["L+D"]["counts"]
    head = replay(held, ["L", "L+D"], WithHead(kind))["configs"]["L+D"]
    assert head["label_source"] == "model" and head["counts"]["labels_model"] == 3
    oracle = replay(held, ["L", "L+D"], WithHead(kind), labels="truth")
    assert oracle["configs"]["L+D"]["label_source"] == "truth"   # in place of the head too
    assert oracle["configs"]["L+D"]["counts"]["labels_frame"] == 3
    assert "| L+D (oracle labels) |" in table(oracle)
    with pytest.raises(InputError, match="labels="):
        replay(held, ["L"], None, labels="world")


def test_no_silent_zero_a_model_below_eps_is_named_and_counted(caplog):
    from distill.eval.replay import FrameListSource, SyntheticSource
    from distill.runtime.backend import Inference

    held = FrameListSource.of(SyntheticSource("glass_corridor", frames=3, seed=3, size=(48, 64)))

    class Tiny(LabelBackend):     # the teacher's depth in units 10^4 too small
        def infer(self, rgb):
            return Inference(np.asarray(self.current, np.float32) * 1e-5, self.kind, None, 0.0)

    with caplog.at_level("WARNING"):
        res = replay(held, ["L", "L+D"], Tiny(held.teacher_kind))
    h = res["configs"]["L+D"]["learned_health"]
    assert h["frames_without_learned"] == 3 and h["below_eps"] == 3
    assert len(res["warnings"]) == 1 and "calibration.eps" in res["warnings"][0]
    assert res["warnings"][0].startswith("L+D: no learned pixels in 3 of 3 frames")
    assert "calibration.eps" in caplog.text
    fine = replay(held, ["L", "L+D"], LabelBackend(held.teacher_kind))
    assert fine["warnings"] == [] and fine["configs"]["L+D"]["learned_health"]["below_eps"] == 0
    assert "learned_health" not in fine["configs"]["L"]   # no learned depth, nothing to say
