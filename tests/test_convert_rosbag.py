"""ROS bag converter on tiny bags written with rosbags (ROS2 sqlite3 and mcap, ROS1)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from distill.config import ConfigError, compose
from distill.data.convert import rosbag
from distill.data.framestore import FrameRef, FrameStore, FrameStoreError

H, W = 6, 8
RGB_T = [1.0, 1.1, 1.2, 1.3]
# depth: 5 ms, 10 ms, 0 ms from rgb 0..2; 1.212 loses to 1.2 (superseded); 1.35 is 50 ms from
# rgb 3, beyond the 20 ms max skew (rgb 3 is dropped, the message counted beyond_skew)
DEPTH_T = [1.005, 1.09, 1.2, 1.212, 1.35]
K = [5.0, 0.0, 3.5, 0.0, 5.0, 2.5, 0.0, 0.0, 1.0]


class Msgs:
    """Builds sensor messages of one typestore (ROS2 Humble or ROS1 Noetic)."""

    def __init__(self, ros1: bool = False):
        self.ros1 = ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    def header(self, t: float, frame: str = "camera"):
        sec, nsec = divmod(int(round(t * 1e9)), 1_000_000_000)
        stamp = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        extra = {"seq": 0} if self.ros1 else {}
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def image(self, t: float, arr: np.ndarray, enc: str):
        arr = np.ascontiguousarray(arr)
        h, w = arr.shape[:2]
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(t), height=h, width=w, encoding=enc, is_bigendian=0,
            step=arr.nbytes // h, data=arr.view(np.uint8).reshape(-1))

    def camera_info(self, t: float, w: int = W, h: int = H):
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                         width=0, do_rectify=False)
        mats = {"d": np.zeros(5), "k": np.array(K), "r": np.eye(3).reshape(-1),
                "p": np.zeros(12)}
        if self.ros1:
            mats = {k.upper(): v for k, v in mats.items()}
        return self.T["sensor_msgs/msg/CameraInfo"](
            header=self.header(t), height=h, width=w, distortion_model="plumb_bob",
            binning_x=0, binning_y=0, roi=roi, **mats)

    def scan(self, t: float, ranges):
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(t, "laser"), angle_min=-1.0, angle_max=1.0, angle_increment=0.5,
            time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=10.0,
            ranges=np.asarray(ranges, np.float32), intensities=np.zeros(0, np.float32))

    def _quat(self, yaw: float):
        return self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                       w=math.cos(yaw / 2))

    def _vec(self, x=0.0, y=0.0, z=0.0, kind="Vector3"):
        return self.T[f"geometry_msgs/msg/{kind}"](x=x, y=y, z=z)

    def odom(self, t: float, x: float, y: float, yaw: float):
        G = "geometry_msgs/msg/"
        pose = self.T[G + "PoseWithCovariance"](
            pose=self.T[G + "Pose"](position=self._vec(x, y, 0.0, "Point"),
                                   orientation=self._quat(yaw)), covariance=np.zeros(36))
        twist = self.T[G + "TwistWithCovariance"](
            twist=self.T[G + "Twist"](linear=self._vec(), angular=self._vec()),
            covariance=np.zeros(36))
        return self.T["nav_msgs/msg/Odometry"](header=self.header(t, "odom"),
                                               child_frame_id="base_link", pose=pose,
                                               twist=twist)

    def tf(self, t: float, parent: str, child: str, x: float, y: float, yaw: float):
        G = "geometry_msgs/msg/"
        tr = self.T[G + "Transform"](translation=self._vec(x, y, 0.0), rotation=self._quat(yaw))
        ts = self.T[G + "TransformStamped"](header=self.header(t, parent), child_frame_id=child,
                                            transform=tr)
        return self.T["tf2_msgs/msg/TFMessage"](transforms=[ts])


def write_bag(path, msgs: Msgs, entries, storage: str = "sqlite3"):
    """entries: (topic, message) or (topic, message, bag time s); written in bag-time order,
    bag time = header stamp unless given (a message that arrives late)."""
    def stamp(m):
        h = m.transforms[0].header if hasattr(m, "transforms") else m.header
        return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec

    def bag_ns(e):
        return int(round(e[2] * 1e9)) if len(e) > 2 else stamp(e[1])

    entries = sorted(entries, key=bag_ns)
    if msgs.ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer, ser = Writer1(path), msgs.ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer, ser = Writer(path, version=9, storage_plugin=plugin), msgs.ts.serialize_cdr
    with writer:
        conns = {}
        for e in entries:
            topic, m = e[0], e[1]
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, m.__msgtype__, typestore=msgs.ts)
            writer.write(conns[topic], bag_ns(e), ser(m, m.__msgtype__))


def rgb_at(k: int) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    return np.stack([(x * 20 + k) % 256, (y * 30 + k) % 256, np.full_like(x, 10 * k)],
                    -1).astype(np.uint8)


def depth_mm_at(k: int) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W]
    d = (1000 + 100 * k + 10 * y + x).astype(np.uint16)
    d[0, 0] = 0                                    # invalid pixel
    return d


def _basic_entries(m: Msgs):
    e = [("/cam/rgb", m.image(t, rgb_at(k), "rgb8")) for k, t in enumerate(RGB_T)]
    e += [("/cam/depth", m.image(t, depth_mm_at(k), "16UC1")) for k, t in enumerate(DEPTH_T)]
    e += [("/cam/info", m.camera_info(1.0))]
    e += [("/scan", m.scan(t, [1.0 + k, np.inf, np.nan, 2.5, -np.inf]))
          for k, t in enumerate(RGB_T)]
    e += [("/odom", m.odom(t + 0.01, float(k), -float(k), 0.3 * k)) for k, t in enumerate(RGB_T)]
    return e


def _cfg(bag, out, *extra):
    return compose("convert_rosbag", [
        f"bag={bag}", f"out={out}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
        "topics.camera_info=/cam/info", "topics.scan=/scan", "topics.odom=/odom", *extra])


def _check_basic_store(out, seq):
    store = FrameStore(out)
    assert store.sequences == [seq] and store.meta.splits == {"train": [seq]}
    assert len(store) == 3
    assert store.camera.size == (H, W) and store.camera.fx == 5.0 and store.camera.cx == 3.5
    assert store.meta.lidar.num_beams == 5 and store.meta.lidar.angle_increment == 0.5
    for k in range(3):
        fr = store.read(FrameRef(seq, k))
        np.testing.assert_array_equal(fr.rgb, rgb_at(k))
        want = depth_mm_at(k).astype(np.float32) / 1000        # 16UC1 mm -> m
        np.testing.assert_allclose(fr.tof, want, atol=1e-6)
        assert fr.tof[0, 0] == 0 and fr.conf[0, 0] == 0         # invalid depth, conf 0
        assert (fr.conf[want > 0] == 1).all()                    # no confidence topic
        assert fr.stamp_ns == int(round(RGB_T[k] * 1e9))
        assert fr.pose == pytest.approx((k, -k, 0.3 * k), abs=1e-6)  # yaw from quaternion
        assert fr.scan[0] == 1.0 + k and np.isposinf(fr.scan[1]) and np.isnan(fr.scan[2])
        assert np.isneginf(fr.scan[4])                           # REP-117 kept
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_written"] == 3
    assert rep["frames_dropped"] == {"no_depth_within_20ms": 1}
    depth = rep["streams"]["/cam/depth"]
    assert (depth["read"], depth["matched"], depth["superseded"], depth["beyond_skew"]) == \
        (5, 3, 1, 1)
    assert rep["streams"]["/cam/rgb"]["read"] == 4
    assert rep["streams"]["/odom"]["matched"] == 4               # rgb 3 had an odom match
    return rep


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_16uc1(tmp_path, storage, capsys):
    bag = tmp_path / "run1"
    write_bag(bag, Msgs(), _basic_entries(Msgs()), storage)
    out = tmp_path / "store"
    assert rosbag.run(_cfg(bag, out, "T_base_lidar=[1,0,0,0.1,0,1,0,0,0,0,1,0.2,0,0,0,1]")) == 0
    assert "no_depth_within_20ms" in capsys.readouterr().out
    _check_basic_store(out, "run1")
    store = FrameStore(out)
    assert store.meta.lidar.height == pytest.approx(0.2)


def test_ros1_bag(tmp_path):
    m = Msgs(ros1=True)
    bag = tmp_path / "run1.bag"
    write_bag(bag, m, _basic_entries(m))
    out = tmp_path / "store"
    rosbag.run(_cfg(bag, out, "typestore=ros1_noetic"))
    rep = _check_basic_store(out, "run1")
    assert any("T_base_camera not configured" in n for n in rep["notes"])


def test_32fc1_confidence_tf_chain_and_every_n(tmp_path):
    m = Msgs()
    e = [("/cam/rgb", m.image(t, rgb_at(k)[..., ::-1], "bgr8")) for k, t in enumerate(RGB_T)]
    d = np.full((H, W), 2.0, np.float32)
    d[0, 0], d[0, 1], d[0, 2], d[0, 3] = np.nan, np.inf, 0.0, -1.0   # all invalid
    d[1, 1] = 1.2345
    e += [("/cam/depth", m.image(t, d, "32FC1")) for t in RGB_T]
    amp = np.full((H, W), 500, np.uint16)
    amp[2, 2], amp[2, 3] = 2000, 0
    e += [("/cam/amp", m.image(t + 0.003, amp, "16UC1")) for t in RGB_T]
    e += [("/tf_static", m.tf(0.5, "map", "odom", 1.0, 0.0, math.pi / 2))]
    e += [("/tf", m.tf(t, "odom", "base_link", float(k), 0.0, 0.1 * k))
          for k, t in enumerate(RGB_T)]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    out = tmp_path / "store"
    cfg = compose("convert_rosbag", [
        f"bag={bag}", f"out={out}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
        "topics.confidence=/cam/amp", "confidence_range=[0,1000]", "tf_chain=[map,odom,base_link]",
        "intrinsics={fx: 4.0, fy: 4.0, cx: 3.5, cy: 2.5}", "every_n=2", "sequence=seqA"])
    rosbag.run(cfg)
    store = FrameStore(out)
    assert len(store) == 2                                       # rgb 0 and 2 of 4
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_dropped"] == {"every_n": 2}
    for j, k in enumerate((0, 2)):
        fr = store.read(FrameRef("seqA", j))
        np.testing.assert_array_equal(fr.rgb, rgb_at(k))        # bgr8 -> rgb
        assert (fr.tof[0, :4] == 0).all()                        # NaN, inf, 0, -1 -> invalid
        assert fr.tof[1, 1] == pytest.approx(1.2345, abs=6e-4)
        assert fr.conf[3, 3] == pytest.approx(0.5, abs=1 / 255)  # 500 / 1000
        assert fr.conf[2, 2] == 1.0 and fr.conf[2, 3] == 0.0    # clipped
        assert (fr.conf[0, :4] == 0).all()                       # invalid depth -> conf 0
        # map->odom (1, 0, yaw 90 deg) composed with odom->base (k, 0, yaw 0.1 k)
        assert fr.pose == pytest.approx((1.0, float(k), math.pi / 2 + 0.1 * k), abs=1e-6)
    assert rep["streams"]["tf:odom->base_link"]["matched"] == 4


def test_resize_and_size_errors(tmp_path):
    m = Msgs()
    small = depth_mm_at(0)[::2, ::2]                              # 4x3, registered, half size
    e = [("/cam/rgb", m.image(1.0, rgb_at(0), "rgb8")), ("/cam/depth", m.image(1.0, small,
                                                                                "16UC1")),
         ("/cam/info", m.camera_info(1.0))]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    base = [f"bag={bag}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
            "topics.camera_info=/cam/info"]
    with pytest.raises(ValueError, match="depth is 4x3 but rgb is 8x6.*resize_to"):
        rosbag.run(compose("convert_rosbag", base + [f"out={tmp_path / 'o1'}"]))
    out = tmp_path / "o2"
    rosbag.run(compose("convert_rosbag", base + [f"out={out}", "resize_to=depth"]))
    store = FrameStore(out)
    assert store.camera.size == (3, 4)
    assert store.camera.fx == pytest.approx(2.5) and store.camera.cx == pytest.approx(1.5)
    fr = store.read(FrameRef("b", 0))
    np.testing.assert_allclose(fr.tof, small / 1000, atol=1e-6)
    assert fr.rgb.shape == (3, 4, 3)
    with pytest.raises(FrameStoreError, match="topic /nope .*topics.scan.*not in the bag"):
        rosbag.run(compose("convert_rosbag", base + [f"out={tmp_path / 'o3'}",
                                                     "topics.scan=/nope"]))
    with pytest.raises(Exception, match="topics.depth"):
        rosbag.run(compose("convert_rosbag", [f"bag={bag}", f"out={tmp_path / 'o4'}",
                                              "topics.rgb=/cam/rgb"]))


def test_resize_to_rgb_keeps_depth_registered(tmp_path):
    """Depth 7x5 (registered, lower resolution) resized to the 8x6 rgb: every rgb pixel gets
    the depth pixel whose footprint holds its centre (pixel-centre convention). Odd sizes:
    no rgb centre falls on a depth pixel border, so the expected pixel is unique."""
    m = Msgs()
    dh, dw = 5, 7
    y, x = np.mgrid[0:dh, 0:dw]
    depth = (2000 + 100 * y + 10 * x).astype(np.uint16)          # encodes its own (row, col)
    e = [("/cam/rgb", m.image(1.0, rgb_at(0), "rgb8")),
         ("/cam/depth", m.image(1.0, depth, "16UC1")), ("/cam/info", m.camera_info(1.0))]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    out = tmp_path / "o"
    rosbag.run(compose("convert_rosbag", [
        f"bag={bag}", f"out={out}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
        "topics.camera_info=/cam/info", "resize_to=rgb"]))
    store = FrameStore(out)
    assert store.camera.size == (H, W) and store.camera.fx == 5.0   # rgb intrinsics as given
    fr = store.read(FrameRef("b", 0))
    np.testing.assert_array_equal(fr.rgb, rgb_at(0))
    mm = np.rint(fr.tof * 1000).astype(int)
    rows, cols = (mm - 2000) // 100, (mm % 100) // 10
    # by hand: source index floor((i + 0.5) * 5 / 6) for rows, floor((j + 0.5) * 7 / 8) for
    # columns (cv2.INTER_NEAREST's floor(i * s) gives rows 0 0 1 2 3 4, cols 0 0 1 2 3 4 5 6)
    np.testing.assert_array_equal(rows, np.repeat([[0], [1], [2], [2], [3], [4]], W, 1))
    np.testing.assert_array_equal(cols, np.repeat([[0, 1, 2, 3, 3, 4, 5, 6]], H, 0))
    # registration: the rgb pixel centre lies inside the chosen depth pixel
    v, u = np.mgrid[0:H, 0:W]
    assert (np.abs((v + 0.5) * dh / H - (rows + 0.5)) < 0.5).all()
    assert (np.abs((u + 0.5) * dw / W - (cols + 0.5)) < 0.5).all()


def test_rgb_size_change_is_an_error_naming_topic_and_sizes(tmp_path):
    m = Msgs()
    e = [("/cam/rgb", m.image(1.0, rgb_at(0), "rgb8")),
         ("/cam/rgb", m.image(1.1, rgb_at(1)[:4, :6], "rgb8")),       # 6x4 instead of 8x6
         ("/cam/depth", m.image(1.0, depth_mm_at(0), "16UC1")),
         ("/cam/depth", m.image(1.1, depth_mm_at(1), "16UC1"))]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    base = [f"bag={bag}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
            "intrinsics={fx: 5, fy: 5, cx: 3.5, cy: 2.5}"]
    with pytest.raises(FrameStoreError, match=r"/cam/rgb message 1: rgb is 6x4, expected 8x6"):
        rosbag.run(compose("convert_rosbag", base + [f"out={tmp_path / 'o1'}"]))
    out = tmp_path / "o2"                                            # skip: dropped, counted
    rosbag.run(compose("convert_rosbag", base + [f"out={out}", "on_error=skip"]))
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_written"] == 1 and rep["frames_dropped"] == {"decode_error:rgb": 1}


def test_frame_index_follows_stamps_when_messages_arrive_out_of_order(tmp_path):
    """Depth of frame 0 arrives (bag time) after frame 1 is complete: indices and
    frames.csv must still follow the stamps."""
    m = Msgs()
    e = [("/cam/rgb", m.image(t, rgb_at(k), "rgb8")) for k, t in enumerate(RGB_T[:3])]
    e += [("/cam/depth", m.image(1.0, depth_mm_at(0), "16UC1"), 1.25),   # late
          ("/cam/depth", m.image(1.1, depth_mm_at(1), "16UC1"), 1.15),
          ("/cam/depth", m.image(1.2, depth_mm_at(2), "16UC1"), 1.21)]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    out = tmp_path / "o"
    rosbag.run(compose("convert_rosbag", [
        f"bag={bag}", f"out={out}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
        "intrinsics={fx: 5, fy: 5, cx: 3.5, cy: 2.5}"]))
    store = FrameStore(out)
    infos = store.frame_infos("b")
    assert [fi.index for fi in infos] == [0, 1, 2]
    assert [fi.stamp_ns for fi in infos] == [int(round(t * 1e9)) for t in RGB_T[:3]]
    rows = (out / "b" / "frames.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[1]) for r in rows] == [int(round(t * 1e9)) for t in RGB_T[:3]]
    for k in range(3):
        fr = store.read(FrameRef("b", k))
        np.testing.assert_array_equal(fr.rgb, rgb_at(k))
        np.testing.assert_allclose(fr.tof, depth_mm_at(k) / 1000, atol=1e-6)


def test_option_checks(tmp_path):
    base = [f"bag={tmp_path / 'none'}", f"out={tmp_path / 'o'}", "topics.rgb=/a",
            "topics.depth=/b"]
    for bad, match in (("depth_scale=0", "depth_scale"), ("depth_scale=-0.001", "depth_scale"),
                       ("every_n=0", "every_n"), ("on_error=ignore", "on_error"),
                       ("max_frames=0", "max_frames")):
        with pytest.raises(ConfigError, match=f"convert_rosbag: {match}"):
            rosbag.run(compose("convert_rosbag", base + [bad]))


def test_bad_encoding_raises_or_is_skipped_and_counted(tmp_path):
    m = Msgs()
    e = [("/cam/rgb", m.image(t, rgb_at(k), "yuv422" if k == 1 else "rgb8"))
         for k, t in enumerate(RGB_T)]
    e += [("/cam/depth", m.image(t, depth_mm_at(k), "16UC1")) for k, t in enumerate(RGB_T)]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    base = [f"bag={bag}", "topics.rgb=/cam/rgb", "topics.depth=/cam/depth",
            "intrinsics={fx: 5, fy: 5, cx: 3.5, cy: 2.5}"]
    with pytest.raises(FrameStoreError, match="/cam/rgb message 1: field 'encoding' is 'yuv422'"):
        rosbag.run(compose("convert_rosbag", base + [f"out={tmp_path / 'o1'}"]))
    out = tmp_path / "o2"
    rosbag.run(compose("convert_rosbag", base + [f"out={out}", "on_error=skip"]))
    rep = json.loads((out / "convert_report.json").read_text())
    assert rep["frames_written"] == 3 and rep["frames_dropped"] == {"decode_error:rgb": 1}
    assert rep["counts"]["decode_error:/cam/rgb"] == 1
    store = FrameStore(out)
    # indices are positions in stamp order: the skipped frame 1 leaves a gap
    assert [fi.index for fi in store.frame_infos("b")] == [0, 2, 3]
    np.testing.assert_array_equal(store.read(FrameRef("b", 2)).rgb, rgb_at(2))


def test_compressed_rgb_and_compressed_depth(tmp_path):
    m = Msgs()
    CI = m.T["sensor_msgs/msg/CompressedImage"]

    def png(arr):
        return np.frombuffer(cv2.imencode(".png", arr)[1].tobytes(), np.uint8)

    e = [("/cam/rgb/compressed", CI(header=m.header(t), format="rgb8; png compressed bgr8",
                                    data=png(rgb_at(k)[..., ::-1].copy())))
         for k, t in enumerate(RGB_T[:2])]
    header12 = np.zeros(12, np.uint8)                  # compressed_depth_image_transport config
    e += [("/cam/depth/compressedDepth",
           CI(header=m.header(t), format="16UC1; compressedDepth png",
              data=np.concatenate([header12, png(depth_mm_at(k))])))
          for k, t in enumerate(RGB_T[:2])]
    bag = tmp_path / "b"
    write_bag(bag, m, e)
    out = tmp_path / "o"
    rosbag.run(compose("convert_rosbag", [
        f"bag={bag}", f"out={out}", "topics.rgb=/cam/rgb/compressed",
        "topics.depth=/cam/depth/compressedDepth", "stamp=bag",
        "intrinsics={fx: 5, fy: 5, cx: 3.5, cy: 2.5}"]))
    store = FrameStore(out)
    for k in range(2):
        fr = store.read(FrameRef("b", k))
        np.testing.assert_array_equal(fr.rgb, rgb_at(k))
        np.testing.assert_allclose(fr.tof, depth_mm_at(k) / 1000, atol=1e-6)


def test_match_nearest_fates_reuse_and_ties():
    from distill.data.convert.sync import match_nearest

    ref = np.array([100, 200, 300, 400])
    # ref 100: 90 and 110 tie -> the earlier (90); 110 is superseded; 210 serves 200;
    # 300 has nothing within 50; 390 serves 400; 700 is beyond the skew of every frame
    m = match_nearest(ref, np.array([110, 90, 210, 390, 700]), 50, "s")
    np.testing.assert_array_equal(m.index, [1, 2, -1, 3])
    np.testing.assert_array_equal(m.skew_ns, [10, 10, -1, 10])
    assert dict(m.fates) == {"matched": 3, "superseded": 1, "beyond_skew": 1, "reused": 0}
    slow = match_nearest(ref, np.array([150, 390]), 60, "slow")   # 150 serves 100 and 200
    np.testing.assert_array_equal(slow.index, [0, 0, -1, 1])
    assert slow.fates["reused"] == 1 and slow.fates["matched"] == 2
