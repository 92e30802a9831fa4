"""Nav2 gets what our costmap marks (issue 23, part 6): the marking and clearing clouds, the
Nav2 params file, and Nav2's obstacle layer (tests/nav2_obstacle_layer.py) fed the bag."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest
import yaml
from nav2_obstacle_layer import LETHAL as NAV2_LETHAL
from nav2_obstacle_layer import ObstacleLayer, combine_max, scan_to_cloud

from distill.config import compose
from distill.data.synthetic.generate import generate, job_from_config
from distill.eval.replay import LabelBackend, StoreSource, replay
from distill.runtime.costmap import LETHAL, CostmapConfig, RollingCostmap
from distill.runtime.fuse import SOURCE_LEARNED, SOURCE_TOF
from distill.runtime.nav2_params import main as params_main
from distill.runtime.nav2_params import nav2_params
from distill.runtime.observation_clouds import in_camera_frame, observation_clouds
from distill.runtime.pipeline import named_config
from distill.runtime.ros_messages import quaternion_matrix
from distill.runtime.safeguards import MarkPersistence

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """The glass corridor (30 frames) replayed under L and L+D into an mcap bag."""
    tmp = tmp_path_factory.mktemp("nav2")
    store = tmp / "glass"
    generate(job_from_config(compose("synth", [
        f"out={store}", "scene=glass_corridor", "frames=30", "sequence_length=30", "seed=2",
        "rig.width=160", "rig.height=120", "workers=0"])), progress=False)
    replay(StoreSource(store), ["L", "L+D"], LabelBackend("relative_depth"), out=tmp / "o",
           bag=True, progress=False)
    # with the frames' labels (an oracle) glass_keep has panes to keep: the kept layer
    replay(StoreSource(store), ["L+D"], LabelBackend("relative_depth"), out=tmp / "k",
           bag=True, progress=False, labels="truth")
    return (*read_bag(tmp / "o" / "replay_bag" / "replay_bag.mcap"),
            read_bag(tmp / "k" / "replay_bag" / "replay_bag.mcap"))


def _matrix(tr) -> np.ndarray:
    T = np.eye(4)
    r, p = tr.transform.rotation, tr.transform.translation
    T[:3, :3] = quaternion_matrix(r.x, r.y, r.z, r.w)
    T[:3, 3] = p.x, p.y, p.z
    return T


def read_bag(path):
    """Every message by stamp, read with the official MCAP reader (mcap + mcap-ros2)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    frames: dict[int, dict] = collections.defaultdict(dict)
    static: dict[str, np.ndarray] = {}
    with open(path, "rb") as f:
        for _, channel, message, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/tf_static":
                static.update({t.child_frame_id: _matrix(t) for t in msg.transforms})
            elif channel.topic == "/tf":
                frames[message.log_time]["odom_base"] = _matrix(msg.transforms[0])
            else:
                frames[message.log_time][channel.topic] = msg
    return [frames[t] for t in sorted(frames)], static


def _xyz(cloud) -> np.ndarray:
    a = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, cloud.point_step // 4)
    return a[:, :3].astype(np.float64)


def _grid(msg) -> tuple[np.ndarray, tuple[int, int], float]:
    res = float(msg.info.resolution)
    lethal = np.asarray(msg.data, np.int8).reshape(msg.info.height, msg.info.width) == 100
    return lethal, (int(round(msg.info.origin.position.x / res)),
                    int(round(msg.info.origin.position.y / res))), res


def test_every_marking_point_lands_on_a_lethal_cell_of_its_frame(bag):
    frames, static, _ = bag
    assert len(frames) == 30 and set(static) == {"camera", "laser"}
    assert frames[0]["/l_d/obstacles"].header.frame_id == "camera"
    n_points = 0
    for fr in frames:
        lethal, (ox, oy), res = _grid(fr["/l_d/costmap"])
        T = fr["odom_base"] @ static["camera"]
        pts = _xyz(fr["/l_d/obstacles"]) @ T[:3, :3].T + T[:3, 3]
        cells = np.floor(pts[:, :2] / res + 1e-6).astype(int) - (ox, oy)
        inside = ((cells >= 0) & (cells < lethal.shape[::-1])).all(1)
        assert inside.all()                      # the node keeps only in-window points
        assert lethal[cells[:, 1], cells[:, 0]].all()   # 100 %, every frame
        n_points += len(pts)
        assert len(_xyz(fr["/l_d/clearing"])) >= len(pts)
    assert n_points > 1000
    assert "/l/obstacles" in frames[0] and len(frames[0]["/l/obstacles"].data) == 0


def _rebuild(frames, static, ns):
    """Nav2's layers, as the shipped params file wires them, fed the bag; per frame the
    lethal cells only ours has and only Nav2's has."""
    p = yaml.safe_load((ROOT / "conf" / "nav2" / "local_costmap.yaml").read_text())
    p = p["local_costmap"]["local_costmap"]["ros__parameters"]
    res = p["resolution"]
    n = int(round(p["width"] / res))
    names = [k for k in p["plugins"] if k != "inflation_layer"]
    layers = [ObstacleLayer(n, n, res, p[k], p["robot_radius"]) for k in names]
    out = []
    for fr in frames:
        ours, origin, _ = _grid(fr[f"{ns}/costmap"])
        T_ob = fr["odom_base"]
        robot = (T_ob[0, 3], T_ob[1, 3], math.atan2(T_ob[1, 0], T_ob[0, 0]))
        T_oc, T_ol = T_ob @ static["camera"], T_ob @ static["laser"]
        sc = fr["/scan"]
        pts = scan_to_cloud(np.asarray(sc.ranges), sc.angle_min, sc.angle_increment,
                            sc.range_min, sc.range_max, inf_is_valid=True)
        obs = {"scan": (T_ol[:3, 3], pts @ T_ol[:3, :3].T + T_ol[:3, 3])}
        if f"{ns}/clearing" in fr:
            for src, topic in (("depth_marking", "obstacles"), ("depth_clearing", "clearing"),
                               ("kept", "kept")):
                obs[src] = (T_oc[:3, 3], _xyz(fr[f"{ns}/{topic}"]) @ T_oc[:3, :3].T + T_oc[:3, 3])
        for layer in layers:
            layer.place(origin)
            layer.update(robot, obs)
        nav2 = combine_max([layer.layer() for layer in layers]) == NAV2_LETHAL
        out.append((int((ours & ~nav2).sum()), int((nav2 & ~ours).sum()), ours.size))
    return np.array(out)


def test_nav2_layers_fed_the_bag_rebuild_the_costmap_cell_for_cell(bag):
    frames, static, (kept_frames, kept_static) = bag
    for ns in ("/l", "/l_d"):
        diff = _rebuild(frames, static, ns)
        assert diff[:, :2].sum() == 0, (ns, diff[:, :2].tolist())
    # the panes glass_keep holds: their own layer, which no ray clears
    assert sum(len(_xyz(f["/l_d/kept"])) for f in kept_frames) > 0
    diff = _rebuild(kept_frames, kept_static, "/l_d")
    assert diff[:, :2].sum() == 0, diff[:, :2].tolist()


def test_the_shipped_params_file_is_the_generated_one(capsys):
    assert params_main(["--config", "L+D"]) == 0
    assert capsys.readouterr().out == (ROOT / "conf" / "nav2" / "local_costmap.yaml").read_text()
    p = nav2_params(named_config("L+D"))["local_costmap"]["local_costmap"]["ros__parameters"]
    depth = p["depth_layer"]
    assert p["plugins"] == ["scan_layer", "depth_layer", "kept_layer", "inflation_layer"]
    assert p["kept_layer"]["kept"]["marking"] and not p["kept_layer"]["kept"]["clearing"]
    assert depth["depth_marking"]["marking"] and not depth["depth_marking"]["clearing"]
    assert depth["depth_clearing"]["clearing"] and not depth["depth_clearing"]["marking"]
    assert depth["depth_marking"]["topic"] == "/distill_fusion/obstacles"
    assert p["scan_layer"]["scan"]["obstacle_max_range"] == 2.5
    assert "depth_layer" not in nav2_params(named_config("L"))["local_costmap"][
        "local_costmap"]["ros__parameters"]
    assert params_main(["--config", "A5"]) == 2          # class-aware inflation: refused
    assert "class-aware" in capsys.readouterr().err


def test_observation_clouds_hold_back_pending_and_footprint_points():
    cm = RollingCostmap(CostmapConfig(), (0.0, 0.0))
    cam = np.array([0.1, 0.0, 0.3])
    # three learned points in one cell 1 m ahead (pending: persistence 3 of 5, first frame),
    # a ToF point 1.5 m ahead, one under the robot, one 4 m ahead (beyond both ranges)
    cloud = np.array([[1.1, 0.02, 0.5], [1.11, 0.01, 0.6], [1.12, 0.03, 0.4],
                      [1.6, 0.0, 0.5], [0.05, 0.0, 0.4], [4.1, 0.0, 0.5]], np.float32)
    src = np.array([SOURCE_LEARNED] * 3 + [SOURCE_TOF] * 3, np.uint8)
    world = cloud[:, :2].astype(np.float64)
    pers = MarkPersistence(3, 5, cm.layer.shape)
    r, c, inside = cm.world_to_cell(world[:3])
    pers.filter(cm.origin_cell, r, c, inside)
    from distill.runtime.costmap import SENSOR_DEPTH, Observation

    cm.update((0.0, 0.0), [Observation(cam[:2], world[3:], np.ones(3, bool), True, True,
                                       sensor=SENSOR_DEPTH)])
    out = observation_clouds(cloud, world, src, None, cam[:2], cm, pers, clearing=True)
    assert out.marking.tolist() == [cloud[3].tolist()]     # the ToF point only
    assert out.under_footprint == 1
    rows, cols, _ = cm.world_to_cell(out.marking[:, :2].astype(np.float64))
    assert (cm.layer[rows, cols] == LETHAL).all()
    assert np.array_equal(out.clearing, cloud)   # every ray, as it is (the costmap clips)
    none = observation_clouds(cloud, world, src, None, cam[:2], cm, pers, clearing=False)
    assert len(none.clearing) == 0
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]     # optical frame: z ahead, x right
    T[:3, 3] = cam
    p = in_camera_frame(np.array([[1.1, -0.2, 0.3]]), T)
    assert np.allclose(p, [[0.2, 0.0, 1.0]], atol=1e-6)
