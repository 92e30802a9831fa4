"""ROS bags (ROS1 .bag, ROS2 sqlite3 / mcap) -> frame store, read with ``rosbags``.

Two passes over the bag. The first deserialises every configured message to learn its stamp
(header stamp by default) and keeps the small ones (camera_info, LaserScan ranges, poses,
transforms); it then synchronises every stream to the rgb stream by nearest stamp within a
per-stream maximum skew (:mod:`distill.data.convert.sync`). The second pass decodes only
the images the chosen frames need and hands each frame on as soon as its parts are in, so a
long bag never sits in memory. :class:`BagFrames` is that reader; :func:`convert_rosbag`
writes its frames to a store and ``distill run rosbag.bag=...`` replays them directly.

Mapping: rgb (Image rgb8/bgr8/rgba8/bgra8/mono8 or CompressedImage) -> rgb; depth (Image
16UC1/mono16 millimetres times ``depth_scale``, or 32FC1 metres; NaN, inf and <= 0 invalid;
or a PNG CompressedImage / compressedDepth 16UC1) -> tof; confidence (optional Image
8UC1/16UC1/32FC1, e.g. the IR amplitude) -> conf = clip((v - low) / (high - low), 0, 1),
0 where the depth is invalid; without it conf = 1 where the depth is valid. LaserScan ->
scan (ranges verbatim, REP-117) with its angles and limits in dataset.yaml; Odometry or a
tf chain -> pose (x, y, yaw).
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from distill.config import ConfigError, to_dataclass
from distill.data.convert import (
    REPORT_FILE,
    ConvertReport,
    as_matrix,
    camera_from_intrinsics,
    check_common_options,
    check_required,
    options_dict,
    skew_ns,
    target_size,
    thin_frames,
    yaw_from_quaternion,
)
from distill.data.convert.sync import StreamMatch, match_nearest
from distill.data.framestore import Camera, FrameStoreError, FrameStoreWriter, Lidar, StoreMeta
from distill.data.resize import resize_image, resize_nearest, scale_camera
from distill.runtime.ros_messages import (
    COMPRESSED_IMAGE,
    IMAGE,
    MessageError,
    quaternion_matrix,
    raw_image,
    to_confidence,
    to_depth,
    to_rgb,
)

COMPRESSED = COMPRESSED_IMAGE
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"



@dataclass
class RosbagTopics:
    """Topic names; rgb and depth are required, the others optional (None = absent)."""

    rgb: str | None = None
    depth: str | None = None
    confidence: str | None = None
    camera_info: str | None = None
    scan: str | None = None
    odom: str | None = None
    tf: str = "/tf"
    tf_static: str = "/tf_static"


@dataclass
class RosbagOptions:
    """Options of :func:`convert_rosbag` (``conf/convert_rosbag.yaml`` besides bag and out)."""

    topics: RosbagTopics = field(default_factory=RosbagTopics)
    name: str | None = None            # dataset name; None: the sequence name
    sequence: str | None = None        # sequence name; None: the bag's file/folder name
    split: str = "train"
    overwrite: bool = False
    tf_chain: list[str] | None = None  # e.g. [map, odom, base_link] -> pose of the last
    max_skew_ms: dict[str, float] = field(default_factory=lambda: {
        "depth": 20.0, "confidence": 20.0, "scan": 50.0, "pose": 50.0})
    stamp: str = "header"              # header | bag (receive time)
    every_n: int = 1
    max_frames: int | None = None
    resize_to: Any = None              # None | rgb | depth | [H, W]
    depth_scale: float = 0.001         # metres per unit of 16UC1 depth
    confidence_range: list[float] | None = None  # [low, high] raw -> 0..1; None: dtype range
    intrinsics: dict[str, float] | None = None   # {fx, fy, cx, cy}; wins over camera_info
    T_base_camera: Any = None
    T_base_lidar: Any = None
    require_pose: bool = True
    typestore: str = "ros2_humble"     # for bags without embedded message definitions
    rgb_ext: str = ".png"
    on_error: str = "raise"            # raise | skip (undecodable frames dropped, counted)

    def __post_init__(self) -> None:
        if isinstance(self.topics, dict):
            self.topics = to_dataclass(RosbagTopics, self.topics, "convert_rosbag.topics")


@dataclass
class _Stream:
    """Stamps (and, for small messages, payloads) of one topic from the first pass."""

    topic: str
    stamps: list[int] = field(default_factory=list)
    keys: list[tuple[int, int]] = field(default_factory=list)  # (connection id, ordinal)
    data: list[Any] = field(default_factory=list)

    def array(self) -> np.ndarray:
        return np.asarray(self.stamps, dtype=np.int64)


# --------------------------------------------------------------------------- decoding


def _stamp(msg: Any, bag_ns: int, mode: str, counts: Counter[str]) -> int:
    if mode == "bag":
        return int(bag_ns)
    st = msg.header.stamp
    ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    if ns == 0:
        counts["header_stamp_zero_used_bag_time"] += 1
        return int(bag_ns)
    return ns


def _transform(tf: Any) -> np.ndarray:
    t, q = tf.translation, tf.rotation
    m = np.eye(4)
    m[:3, :3] = quaternion_matrix(q.x, q.y, q.z, q.w)
    m[:3, 3] = (t.x, t.y, t.z)
    return m


def _pose_of(m: np.ndarray) -> tuple[float, float, float]:
    return float(m[0, 3]), float(m[1, 3]), float(np.arctan2(m[1, 0], m[0, 0]))


# --------------------------------------------------------------------------- conversion


class BagFrames:
    """A bag's synchronised frames without a frame store: what the converter writes and what
    ``distill run`` replays directly.

    Opening runs the first pass (index, synchronise, select) and builds :attr:`meta`, the
    store description of the frames; :meth:`frames` runs the second pass and yields
    ``(index, frame, arrays)`` in index (= stamp) order, where ``frame`` has ``stamp`` (ns) and
    ``pose`` and ``arrays`` holds rgb, tof, conf and, with a scan topic, scan. Drops and
    decode errors are counted in :attr:`report`. Use as a context manager.
    """

    def __init__(self, bag: str | Path | list[str | Path], options: RosbagOptions | None = None,
                 out: str | Path = ""):
        opt = options or RosbagOptions()
        self.paths = [Path(p) for p in (bag if isinstance(bag, list | tuple) else [bag])]
        self.opt = opt
        _check_options(opt)
        topics = opt.topics
        for p in self.paths:
            if not p.exists():
                raise FrameStoreError(f"{p}: bag not found (a ROS1 .bag file or a ROS2 bag "
                                      f"folder)")
        self.report = report = ConvertReport("rosbag", ", ".join(str(p) for p in self.paths),
                                             str(out))
        self.seq = seq = opt.sequence or self.paths[0].stem
        self.reader = _open_reader(self.paths, opt.typestore)
        try:
            self.conns = _connections(self.reader, topics, opt.tf_chain is not None,
                                      self.paths[0])
            index = _first_pass(self.reader, self.conns, opt, report)
            rgb = index["rgb"]
            if not rgb.stamps:
                raise FrameStoreError(f"{self.paths[0]}: topic {topics.rgb} has no messages")
            if not index["depth"].stamps:
                raise FrameStoreError(f"{self.paths[0]}: topic {topics.depth} has no messages")
            order = np.argsort(rgb.array(), kind="stable")
            ref = rgb.array()[order]
            matches = _synchronise(ref, index, opt, report)
            self.selected = _select_frames(order, ref, matches, index, opt, report)
            self.hw = target_size(opt.resize_to, index["rgb_hw"], index["depth_hw"],
                                  f"{self.paths[0]}: {topics.depth}")
            camera = _camera(index, opt, self.hw, self.paths[0], report)
            lidar = _lidar(index, opt, report) if topics.scan else None
        except BaseException:
            self.reader.close()
            raise
        mods = ("rgb", "tof", "conf") + (("scan",) if topics.scan else ())
        T_base_camera = as_matrix(opt.T_base_camera, "convert_rosbag.T_base_camera")
        if opt.T_base_camera is None:
            report.notes.append("T_base_camera not configured: identity written")
        self.meta = StoreMeta(
            name=opt.name or seq, camera=camera, T_base_camera=T_base_camera, lidar=lidar,
            modalities=mods, rgb_ext=opt.rgb_ext, splits={opt.split: [seq]}, sequences=[seq],
            source=f"rosbag: {report.source}",
            extra={"rosbag": {"bags": [str(p) for p in self.paths],
                              "topics": {k: v for k, v in vars(topics).items() if v},
                              "stamp": opt.stamp, "max_skew_ms": dict(opt.max_skew_ms),
                              "pose": index["pose_source"],
                              "confidence": _conf_doc(opt)}},
        )

    def frames(self):
        """The second pass: ``(index, frame, arrays)`` in index order (see the class doc)."""
        done: dict[int, tuple[dict[str, Any], dict[str, np.ndarray]]] = {}
        nxt, total = 0, len(self.selected)
        for fi, arrays in _second_pass(self.reader, self.conns, self.selected, self.hw,
                                       self.opt, self.seq, self.report):
            done[fi] = (self.selected[fi], arrays)
            while nxt < total and (nxt in done or self.selected[nxt].get("failed")):
                if nxt in done:
                    frame, arr = done.pop(nxt)
                    yield nxt, frame, arr
                nxt += 1
        for fi in sorted(done):
            yield fi, *done.pop(fi)

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> BagFrames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def convert_rosbag(bag: str | Path | list[str | Path], out: str | Path,
                   options: RosbagOptions | None = None) -> ConvertReport:
    """Convert a ROS1 bag (or several split .bag files) or a ROS2 bag folder; see module doc."""
    out = Path(out)
    with BagFrames(bag, options, out) as bf:
        report, seq, topics = bf.report, bf.seq, bf.opt.topics
        written = 0
        with FrameStoreWriter(out, bf.meta, overwrite=bf.opt.overwrite) as writer:
            for fi, frame, arrays in bf.frames():
                writer.write(seq, fi, frame["stamp"], frame["pose"], **arrays)
                written += 1
        report.sequences[seq] = written
        report.stream(topics.rgb)["written"] = written
        if topics.camera_info and bf.opt.intrinsics is None:
            report.stream(topics.camera_info)["used"] = 1
    report.write_json(out / REPORT_FILE)
    return report


def _check_options(opt: RosbagOptions) -> None:
    t = opt.topics
    missing = [k for k in ("rgb", "depth") if getattr(t, k) in (None, "", "???")]
    if missing:
        raise ConfigError(f"convert_rosbag: topics {missing} are required "
                          f"(pass {' '.join(f'topics.{k}=/topic' for k in missing)})")
    if t.odom and opt.tf_chain:
        raise ConfigError("convert_rosbag: set either topics.odom or tf_chain for the pose, "
                          "not both")
    if opt.tf_chain is not None and len(opt.tf_chain) < 2:
        raise ConfigError(f"convert_rosbag: tf_chain needs at least [parent, child], "
                          f"got {opt.tf_chain}")
    if opt.stamp not in ("header", "bag"):
        raise ConfigError(f"convert_rosbag: stamp must be header or bag, got {opt.stamp!r}")
    check_common_options("convert_rosbag", opt.on_error, opt.every_n, opt.max_frames,
                         opt.depth_scale)
    if opt.confidence_range is not None and (len(opt.confidence_range) != 2
                                             or opt.confidence_range[1]
                                             <= opt.confidence_range[0]):
        raise ConfigError(f"convert_rosbag: confidence_range must be [low, high] with "
                          f"high > low, got {opt.confidence_range}")
    for key in ("depth", "confidence", "scan", "pose"):
        skew_ns(opt.max_skew_ms, key, "convert_rosbag")


BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def _check_bag_path(p: Path) -> None:
    """A ROS 1 ``.bag`` file, a ROS 2 bag folder (``metadata.yaml``), or a single ROS 2
    ``.mcap`` / ``.db3`` file; anything else is named before rosbags sees it."""
    if p.is_dir():
        if not (p / "metadata.yaml").is_file():
            raise FrameStoreError(f"{p}: a folder, but not a ROS 2 bag (it has no "
                                  f"metadata.yaml); give the bag folder or a .bag/.mcap file")
        return
    if p.suffix not in BAG_SUFFIXES:
        raise FrameStoreError(f"{p}: not a ROS bag (a '{p.suffix or 'no'}' suffix; expected "
                              f"a ROS 1 .bag file, a ROS 2 bag folder or a .mcap/.db3 file)")


def _open_reader(paths: list[Path], typestore: str):
    """An opened rosbags ``AnyReader``; a file rosbags cannot read is a FrameStoreError."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        store = get_typestore(Stores[typestore.upper()])
    except KeyError:
        raise ConfigError(f"convert_rosbag: typestore {typestore!r} unknown; one of "
                          f"{[s.name.lower() for s in Stores]}") from None
    for p in paths:
        _check_bag_path(p)
    try:
        reader = AnyReader(paths, default_typestore=store)
        reader.open()
    except Exception as e:  # noqa: BLE001 - rosbags raises a reader error per storage kind
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise FrameStoreError(f"{', '.join(str(p) for p in paths)}: not a readable ROS bag "
                              f"({first})") from None
    return reader


def _connections(reader, topics: RosbagTopics, use_tf: bool, where: Path) -> dict[str, list]:
    """Connections per role, checking that each configured topic exists with a usable type."""
    allowed = {"rgb": (IMAGE, COMPRESSED), "depth": (IMAGE, COMPRESSED),
               "confidence": (IMAGE, COMPRESSED), "camera_info": (CAMERA_INFO,),
               "scan": (LASER_SCAN,), "odom": (ODOMETRY,), "tf": (TF_MESSAGE,),
               "tf_static": (TF_MESSAGE,)}
    by_topic: dict[str, list] = defaultdict(list)
    for c in reader.connections:
        by_topic[c.topic].append(c)
    out: dict[str, list] = {}
    for role, types in allowed.items():
        topic = getattr(topics, role)
        if not topic or (role in ("tf", "tf_static") and not use_tf):
            continue
        conns = by_topic.get(topic, [])
        if not conns:
            if role == "tf_static":   # static transforms are optional
                continue
            listing = ", ".join(f"{t} [{cs[0].msgtype}]" for t, cs in sorted(by_topic.items()))
            raise FrameStoreError(f"{where}: topic {topic} (topics.{role}) is not in the bag; "
                                  f"topics are: {listing}")
        bad = [c.msgtype for c in conns if c.msgtype not in types]
        if bad:
            raise FrameStoreError(f"{where}: topic {topic} (topics.{role}) has type {bad[0]}, "
                                  f"expected {' or '.join(types)}")
        out[role] = conns
    return out


def _first_pass(reader, conns: dict[str, list], opt: RosbagOptions,
                report: ConvertReport) -> dict[str, Any]:
    topics = opt.topics
    streams = {role: _Stream(getattr(topics, role)) for role in conns}
    role_of = {c.id: role for role, cs in conns.items() for c in cs}
    ordinal: Counter[int] = Counter()
    hops = list(zip(opt.tf_chain[:-1], opt.tf_chain[1:], strict=True)) if opt.tf_chain else []
    tf_dyn: dict[tuple[str, str], _Stream] = {h: _Stream(f"tf:{h[0]}->{h[1]}") for h in hops}
    tf_static: dict[tuple[str, str], np.ndarray] = {}
    tf_pairs: Counter[str] = Counter()
    info: dict[str, Any] = {"rgb_hw": None, "depth_hw": None, "camera_info_msg": None,
                            "scan_meta": None, "pose_source": None}
    all_conns = [c for cs in conns.values() for c in cs]
    for conn, bag_ns, raw in tqdm(reader.messages(connections=all_conns), desc="index bag",
                                  total=sum(c.msgcount for c in all_conns), disable=None):
        role = role_of[conn.id]
        key = (conn.id, ordinal[conn.id])
        ordinal[conn.id] += 1
        st = streams[role]
        counts = report.stream(st.topic)
        counts["read"] += 1
        msg = reader.deserialize(raw, conn.msgtype)
        where = f"{conn.topic} message {key[1]}"
        if role in ("tf", "tf_static"):
            for tf in msg.transforms:
                pair = (tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/"))
                tf_pairs[f"{pair[0]}->{pair[1]}"] += 1
                for hop in hops:
                    if pair not in (hop, hop[::-1]):
                        continue
                    m = _transform(tf.transform)
                    m = m if pair == hop else np.linalg.inv(m)
                    if role == "tf_static":
                        tf_static[hop] = m
                    else:
                        s = tf_dyn[hop]
                        s.stamps.append(_stamp(tf, bag_ns, opt.stamp, counts))
                        s.data.append(m)
            continue
        stamp = _stamp(msg, bag_ns, opt.stamp, counts)
        st.stamps.append(stamp)
        st.keys.append(key)
        if role in ("rgb", "depth") and info[f"{role}_hw"] is None:
            try:
                arr, _ = raw_image(msg, conn.msgtype, where)
            except MessageError as e:
                raise FrameStoreError(str(e)) from None
            info[f"{role}_hw"] = arr.shape[:2]
        elif role == "camera_info" and info["camera_info_msg"] is None:
            info["camera_info_msg"] = (msg, conn.topic)
        elif role == "scan":
            ranges = np.asarray(msg.ranges, dtype=np.float32).reshape(-1)
            if info["scan_meta"] is None:
                info["scan_meta"] = (msg, len(ranges))
            elif len(ranges) != info["scan_meta"][1]:
                raise FrameStoreError(f"{where}: {len(ranges)} ranges, but the first scan of "
                                      f"the topic has {info['scan_meta'][1]}")
            st.data.append(ranges)
        elif role == "odom":
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            st.data.append((float(p.x), float(p.y), yaw_from_quaternion(q.x, q.y, q.z, q.w)))
            if info["pose_source"] is None:
                info["pose_source"] = (f"odometry {conn.topic}: {msg.child_frame_id} in "
                                       f"{msg.header.frame_id}")
    if hops:
        for hop in hops:
            if hop not in tf_static and not tf_dyn[hop].stamps:
                raise FrameStoreError(
                    f"{opt.topics.tf}: no transform {hop[0]} -> {hop[1]} (tf_chain "
                    f"{opt.tf_chain}); transforms seen: {sorted(tf_pairs)}")
        info["pose_source"] = f"tf chain {' -> '.join(opt.tf_chain)}"
        for hop, s in tf_dyn.items():
            report.stream(s.topic)["read"] = len(s.stamps)
            if hop in tf_static:
                report.stream(s.topic)["static"] = 1
        report.counts["tf_transforms_seen"] = sum(tf_pairs.values())
    info.update(streams)
    info["tf_dynamic"] = {h: s for h, s in tf_dyn.items() if h not in tf_static}
    info["tf_static"] = tf_static
    info["tf_hops"] = hops
    return info


def _synchronise(ref: np.ndarray, index: dict[str, Any], opt: RosbagOptions,
                 report: ConvertReport) -> dict[str, StreamMatch]:
    """Match depth, confidence, scan and pose streams to the (sorted) rgb stamps."""
    matches: dict[str, StreamMatch] = {}
    skew_key = {"depth": "depth", "confidence": "confidence", "scan": "scan", "odom": "pose"}
    for role, key in skew_key.items():
        if role in index and isinstance(index[role], _Stream) and getattr(opt.topics, role):
            s = index[role]
            m = match_nearest(ref, s.array(), skew_ns(opt.max_skew_ms, key, "convert_rosbag"),
                              s.topic)
            matches[role] = m
            report.stream(s.topic).update(m.fates)
    for hop, s in index["tf_dynamic"].items():
        m = match_nearest(ref, s.array(), skew_ns(opt.max_skew_ms, "pose", "convert_rosbag"),
                          s.topic)
        matches[f"tf:{hop[0]}->{hop[1]}"] = m
        report.stream(s.topic).update(m.fates)
    return matches


def _select_frames(order: np.ndarray, ref: np.ndarray, matches: dict[str, StreamMatch],
                   index: dict[str, Any], opt: RosbagOptions,
                   report: ConvertReport) -> list[dict[str, Any]]:
    """Frames that have every required part, then every_n / max_frames; drops counted."""
    rgb_stream = index["rgb"]
    use_pose = bool(opt.topics.odom) or bool(opt.tf_chain)
    if not use_pose:
        report.notes.append("no pose source configured (topics.odom or tf_chain): "
                            "frames.csv has empty pose columns")
    kept: list[dict[str, Any]] = []
    for i in range(len(ref)):
        reason = None
        for role in ("depth", "confidence", "scan"):
            if role in matches and not matches[role].ok[i]:
                reason = f"no_{role}_within_{opt.max_skew_ms[role]:g}ms"
                break
        pose = None
        if reason is None and use_pose:
            pose = _frame_pose(i, matches, index)
            if pose is None:
                if opt.require_pose:
                    reason = f"no_pose_within_{opt.max_skew_ms['pose']:g}ms"
                else:
                    report.counts["written_without_pose"] += 1
        if reason is not None:
            report.dropped[reason] += 1
            continue
        frame = {"stamp": int(ref[i]), "pose": pose, "rgb": rgb_stream.keys[order[i]]}
        for role in ("depth", "confidence"):
            if role in matches:
                frame[role] = index[role].keys[matches[role].index[i]]
        if "scan" in matches:
            frame["scan"] = index["scan"].data[matches["scan"].index[i]]
        kept.append(frame)
    return thin_frames(kept, opt.every_n, opt.max_frames, report)


def _frame_pose(i: int, matches: dict[str, StreamMatch], index: dict[str, Any]
                ) -> tuple[float, float, float] | None:
    """Pose of reference frame i from odometry or the composed tf chain; None if unmatched."""
    if "odom" in matches:
        m = matches["odom"]
        return index["odom"].data[m.index[i]] if m.ok[i] else None
    T = np.eye(4)
    for hop in index["tf_hops"]:
        if hop in index["tf_static"]:
            T = T @ index["tf_static"][hop]
            continue
        m = matches[f"tf:{hop[0]}->{hop[1]}"]
        if not m.ok[i]:
            return None
        T = T @ index["tf_dynamic"][hop].data[m.index[i]]
    return _pose_of(T)


def _camera(index: dict[str, Any], opt: RosbagOptions, hw: tuple[int, int], where: Path,
            report: ConvertReport) -> Camera:
    """Intrinsics of the rgb image (config wins over camera_info), scaled to the output."""
    rgb_hw = tuple(index["rgb_hw"])
    h, w = rgb_hw
    if opt.intrinsics is not None:
        cam = camera_from_intrinsics(opt.intrinsics, "convert_rosbag.intrinsics", rgb_hw,
                                     error=ConfigError,
                                     hint="pass intrinsics={fx: .., fy: .., cx: .., cy: ..} "
                                          "of the rgb image")
        report.notes.append("intrinsics from config (camera_info not used)")
    elif index["camera_info_msg"] is not None:
        msg, topic = index["camera_info_msg"]
        info = {"K": msg.k if hasattr(msg, "k") else msg.K, "width": msg.width,
                "height": msg.height}
        cam = camera_from_intrinsics(
            info, f"{where}: {topic} (CameraInfo)", rgb_hw, error=FrameStoreError,
            hint="topics.camera_info must describe the rgb camera, or set "
                 "intrinsics={fx: .., fy: .., cx: .., cy: ..}")
    else:
        raise ConfigError("convert_rosbag: no intrinsics: set topics.camera_info or "
                          "intrinsics={fx: .., fy: .., cx: .., cy: ..}")
    if (h, w) != tuple(hw):
        report.notes.append(f"frames resized from rgb {w}x{h} to {hw[1]}x{hw[0]} "
                            f"(resize_to={opt.resize_to}); intrinsics scaled")
        cam = scale_camera(cam, hw)
    return cam


def _lidar(index: dict[str, Any], opt: RosbagOptions, report: ConvertReport) -> Lidar:
    if index["scan_meta"] is None:
        raise FrameStoreError(f"topic {opt.topics.scan} has no LaserScan messages")
    msg, n = index["scan_meta"]
    T = as_matrix(opt.T_base_lidar, "convert_rosbag.T_base_lidar")
    if opt.T_base_lidar is None:
        report.notes.append("T_base_lidar not configured: identity written")
    lidar = Lidar(T, float(msg.angle_min), float(msg.angle_max), float(msg.angle_increment),
                  float(msg.range_min), float(msg.range_max))
    if lidar.num_beams != n:
        fixed = lidar.angle_min + (n - 1) * lidar.angle_increment
        report.notes.append(f"{opt.topics.scan}: angle_max {lidar.angle_max:.6f} does not give "
                            f"{n} beams; written as angle_min + (n-1) * increment = {fixed:.6f}")
        lidar.angle_max = fixed
    return lidar


def _conf_doc(opt: RosbagOptions) -> str:
    if not opt.topics.confidence:
        return "none: conf = 1 where depth is valid, else 0"
    rng = opt.confidence_range or "the encoding's full range"
    return (f"{opt.topics.confidence}: clip((v - low) / (high - low), 0, 1) with [low, high] = "
            f"{rng}; 0 where depth is invalid")


def _second_pass(reader, conns: dict[str, list], frames: list[dict[str, Any]],
                 hw: tuple[int, int], opt: RosbagOptions, seq: str, report: ConvertReport):
    """Decode the needed images in bag order; yield ``(index, arrays)`` of each frame once it
    is complete (a frame dropped for a decode error gets ``failed`` set)."""
    roles = [r for r in ("rgb", "depth", "confidence") if r in conns]
    needed: dict[tuple[int, int], list[tuple[int, str]]] = defaultdict(list)
    for fi, fr in enumerate(frames):
        for role in roles:
            needed[fr[role]].append((fi, role))
    missing = [len(roles)] * len(frames)
    parts: list[dict[str, np.ndarray]] = [{} for _ in frames]
    failed = [False] * len(frames)
    todo = len(frames)
    ordinal: Counter[int] = Counter()
    image_conns = [c for r in roles for c in conns[r]]
    bar = tqdm(total=len(frames), desc=f"write {seq}", disable=None)
    # frames are in stamp order; a frame's index is its position there, whatever order its
    # messages arrive in (frames dropped for decode errors leave gaps)
    for conn, _bag_ns, raw in reader.messages(connections=image_conns):
        if todo == 0:
            break
        key = (conn.id, ordinal[conn.id])
        ordinal[conn.id] += 1
        users = [(fi, role) for fi, role in needed.pop(key, ()) if not failed[fi]]
        if not users:
            continue
        role = users[0][1]
        where = f"{conn.topic} message {key[1]}"
        try:
            arr = _decode_role(reader.deserialize(raw, conn.msgtype), conn.msgtype, role, hw,
                               opt, where)
        except (FrameStoreError, ValueError) as e:
            if opt.on_error == "raise":
                raise
            report.counts[f"decode_error:{conn.topic}"] += 1
            if len(report.notes) < 50:
                report.notes.append(f"skipped: {e}")
            for fi, _ in users:
                failed[fi] = True
                frames[fi]["failed"] = True
                parts[fi] = {}
                report.dropped[f"decode_error:{role}"] += 1
                todo -= 1
            continue
        for fi, r in users:
            parts[fi][r] = arr
            missing[fi] -= 1
            if missing[fi] == 0:
                arrays = _frame_arrays(seq, fi, frames[fi], parts[fi])
                parts[fi] = {}
                todo -= 1
                bar.update(1)
                yield fi, arrays
    bar.close()
    if todo:
        raise FrameStoreError(f"{report.source}: {todo} frames were still incomplete after the "
                              f"second pass over the bag (bag changed while reading?)")


def _decode_role(msg: Any, msgtype: str, role: str, hw: tuple[int, int], opt: RosbagOptions,
                 where: str) -> np.ndarray:
    """One image message of a role as the frame store holds it (a message that cannot be
    decoded is the frame's FrameStoreError)."""
    try:
        return _decode(msg, msgtype, role, hw, opt, where)
    except MessageError as e:
        raise FrameStoreError(str(e)) from None


def _decode(msg: Any, msgtype: str, role: str, hw: tuple[int, int], opt: RosbagOptions,
            where: str) -> np.ndarray:
    arr, enc = raw_image(msg, msgtype, where)
    if role == "rgb":
        rgb = to_rgb(arr, enc, where)
        if opt.resize_to is None and rgb.shape[:2] != tuple(hw):
            raise FrameStoreError(f"{where}: rgb is {rgb.shape[1]}x{rgb.shape[0]}, expected "
                                  f"{hw[1]}x{hw[0]} like the first rgb image (image size "
                                  f"changed within the bag?); set resize_to to resample")
        return resize_image(rgb, hw)
    if role == "depth":
        d = to_depth(arr, enc, opt.depth_scale, where)
        if opt.resize_to is None and d.shape != tuple(hw):
            raise FrameStoreError(f"{where}: depth is {d.shape[1]}x{d.shape[0]}, expected "
                                  f"{hw[1]}x{hw[0]} like the rgb images")
        return resize_nearest(d, hw)
    c = to_confidence(arr, enc, opt.confidence_range, where)
    if opt.resize_to is None and c.shape != tuple(hw):
        raise FrameStoreError(f"{where}: confidence is {c.shape[1]}x{c.shape[0]}, expected "
                              f"{hw[1]}x{hw[0]} (registered to rgb); set resize_to to resample")
    return resize_nearest(c, hw)


def _frame_arrays(seq: str, index: int, frame: dict[str, Any],
                  parts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A frame's store arrays: rgb, tof, conf (0 where the depth is invalid) and scan."""
    rgb, depth = parts["rgb"], parts["depth"]
    if rgb.shape[:2] != depth.shape:
        raise FrameStoreError(f"{seq}/{index:06d}: rgb {rgb.shape[:2]} and depth {depth.shape} "
                              f"differ (image size changed within the bag?)")
    valid = depth > 0
    if "confidence" in parts:
        conf = np.where(valid, parts["confidence"], np.float32(0)).astype(np.float32)
    else:
        conf = valid.astype(np.float32)
    arrays = {"rgb": rgb, "tof": depth, "conf": conf}
    if "scan" in frame:
        arrays["scan"] = frame["scan"]
    return arrays


# --------------------------------------------------------------------------- CLI


def run(cfg: DictConfig) -> int:
    """``distill data convert-rosbag bag=... out=... topics.rgb=... topics.depth=...``."""
    check_required(cfg, ("bag", "out", "topics.rgb", "topics.depth"), "convert_rosbag")
    d = options_dict(cfg, ("bag", "out"))
    opts = to_dataclass(RosbagOptions, d, "convert_rosbag")
    report = convert_rosbag(list(cfg.bag) if not isinstance(cfg.bag, str) else cfg.bag,
                            cfg.out, opts)
    print(report.table())
    print(f"report: {Path(cfg.out) / REPORT_FILE}")
    return 0
