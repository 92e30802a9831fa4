"""A ROS 2 node around :class:`~distill.runtime.pipeline.FusionPipeline` (needs ``rclpy``,
``message_filters`` and ``tf2_ros`` from a ROS 2 install; nothing here imports them until
the node starts).

Subscribes to an RGB image, a depth image (16UC1 millimetres or 32FC1 metres), an optional
confidence image, the depth camera's CameraInfo and a LaserScan; the robot pose comes from
TF (``odom_frame`` -> ``base_frame``), the camera and LiDAR mountings from TF at the first
frame. Publishes what Nav2's obstacle layer reads (:mod:`.observation_clouds`): the marking
cloud on ``~/obstacles`` (the depth points that marked the costmap this frame), the
clearing cloud on ``~/clearing`` (the points whose rays cleared) and ``~/kept`` (the
marking points of a class no ray clears, ``glass_keep``'s panes), all
PointCloud2 in the depth camera's frame, whose origin is the rays' origin (wire them with
``conf/nav2/local_costmap.yaml``, :mod:`.nav2_params`); and the costmap (OccupancyGrid,
odom frame), and with ``speed_limit_topic`` the safety supervisor's limit
(``nav2_msgs/SpeedLimit``, :func:`~.ros_messages.speed_limit_fields`). Message fields are
built by :mod:`.ros_messages`, the same functions the bag sink uses (tested through it);
incoming images are decoded by the bag converter's functions.

Run: ``python -m distill.runtime.ros_node --ros-args -p bundle:=export/v9 -p config:=L+D``.
Besides the topics and frames of :data:`PARAMS`, every runtime setting of the named
configuration is a parameter under its dotted name, its default the configuration's value
(:func:`node_config`): ``-p costmap.inflation_radius:=0.4 -p safeguards.persistence:=[2,4]``
or a ``--params-file`` with nested keys, the same values as ``distill run runtime.*``.
The paper's stacks P2 and P3 (:func:`node_semantics`): ``-p config:=A5 -p
detector:=yolov8n.yaml [-p segmenter:=sam.yaml] [-p trigger.coverage_below:=0.2]``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from distill.runtime.ros_messages import quaternion_matrix

PARAMS = {
    "bundle": "", "config": "L+D", "rgb_topic": "/camera/color/image_raw",
    "depth_topic": "/camera/depth/image_raw", "confidence_topic": "",
    "camera_info_topic": "/camera/depth/camera_info", "scan_topic": "/scan",
    "base_frame": "base_link", "odom_frame": "odom", "depth_scale": 0.001,
    "sync_slop": 0.02, "cloud_topic": "~/obstacles", "clearing_topic": "~/clearing",
    "kept_topic": "~/kept",
    "costmap_topic": "~/costmap",
    # the paper's stacks P2 / P3: a detector YAML labels the class-aware configurations,
    # a segmenter YAML refines its boxes when the trigger (trigger.*) fires
    "detector": "", "segmenter": "", "refine_boxes": "event",
    # the safety supervisor's speed limit as nav2_msgs/SpeedLimit (needs nav2_msgs; "" off;
    # the supervisor itself: -p supervisor.enabled:=true)
    "speed_limit_topic": "",
}


def node_config(declare: Callable[[str, Any], Any]) -> tuple[dict[str, Any], Any]:
    """The node's parameters and its :class:`~distill.runtime.pipeline.PipelineConfig`.
    ``declare(name, default)`` declares one parameter and returns its value (rclpy's
    ``declare_parameter``; a lookup in the tests). :data:`PARAMS` come first; then every
    setting of the named configuration ``config`` (conf/runtime/: its sources, costmap,
    validity, cloud, calibration and safeguards, by
    :func:`~distill.runtime.pipeline.flat_settings`) with the configuration's own value as
    default, so a parameter that is not given keeps what the configuration says."""
    from distill.runtime.pipeline import flat_settings, named_config, with_settings

    p = {k: declare(k, v) for k, v in PARAMS.items()}
    base = named_config(str(p["config"]))
    flat = flat_settings(base)
    values = {k: declare(k, v) for k, v in flat.items()}
    changed = {k: v for k, v in values.items() if v != flat[k]}
    return p, with_settings(base, changed, f"ros parameters (config {p['config']})")


def node_semantics(p: dict[str, Any], cfg: Any, declare: Callable[[str, Any], Any]
                   ) -> Any:
    """The node's :class:`~distill.runtime.semantics.Semantics` (None without a
    ``detector``): the ONNX detector every frame, the segmenter on events when
    ``segmenter`` is given, with the trigger's rules declared as ``trigger.<rule>``
    parameters (their defaults :class:`~distill.runtime.trigger.TriggerConfig`'s; the
    entropy rule has no producer in the node and is not offered)."""
    from dataclasses import fields

    from distill.core.errors import InputError
    from distill.runtime.trigger import EventTrigger, TriggerConfig

    if not p["detector"]:
        if p["segmenter"]:
            raise InputError("ros parameters: segmenter refines a detector's boxes; give "
                             "detector too")
        return None
    if not cfg.class_aware:
        raise InputError(f"ros parameters: a detector labels the class-aware configurations "
                         f"(A5, A6, L+D+dyn); config {p['config']} is not one")
    from distill.runtime.detector import OnnxDetector
    from distill.runtime.segmenter import OnnxSegmenter
    from distill.runtime.semantics import Semantics

    default = TriggerConfig()
    rules = {f.name: declare(f"trigger.{f.name}", _param(getattr(default, f.name)))
             for f in fields(TriggerConfig) if f.name != "entropy_above"}
    trigger = EventTrigger(TriggerConfig(**{k: tuple(v) if isinstance(v, list) else v
                                            for k, v in rules.items()}))
    seg = OnnxSegmenter(p["segmenter"]) if p["segmenter"] else None
    return Semantics(OnnxDetector(p["detector"]), seg, trigger, str(p["refine_boxes"]))


def _param(v: Any) -> Any:
    """A default as a ROS parameter value (a tuple as a list)."""
    return list(v) if isinstance(v, tuple) else v


def _matrix(tf: Any) -> np.ndarray:
    """A geometry_msgs/TransformStamped as a 4x4 matrix."""
    t, q = tf.transform.translation, tf.transform.rotation
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quaternion_matrix(q.x, q.y, q.z, q.w), (t.x, t.y, t.z)
    return T


def build_node():
    """The node class (defined here so that importing this module needs no ROS)."""
    import message_filters
    import rclpy.time
    from nav_msgs.msg import OccupancyGrid
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node
    from sensor_msgs.msg import CameraInfo, Image, LaserScan, PointCloud2, PointField
    from tf2_ros import Buffer, TransformListener

    from distill.runtime.backend import build_backend
    from distill.runtime.backproject import pointcloud2
    from distill.runtime.observation_clouds import in_camera_frame
    from distill.runtime.pipeline import FusionPipeline, LidarSpec, RuntimeFrame
    from distill.runtime.ros_messages import (
        grid_fields,
        raw_image,
        speed_limit_fields,
        to_confidence,
        to_depth,
        to_rgb,
    )

    class FusionNode(Node):
        def __init__(self) -> None:
            super().__init__("distill_fusion")
            def declare(name: str, default: Any) -> Any:
                # a None default (off / automatic) takes a value of any type when given
                desc = ParameterDescriptor(dynamic_typing=default is None)
                return self.declare_parameter(name, default, desc).value

            p, cfg = node_config(declare)
            self.p = p
            backend = build_backend("onnx", p["bundle"]) if cfg.use_learned else None
            self.pipe = FusionPipeline(cfg, backend)
            self.semantics = node_semantics(p, cfg, declare)
            self.tf = Buffer()
            self.tf_listener = TransformListener(self.tf, self)
            self.K = self.scan = self.lidar = self.T_base_camera = None
            self.create_subscription(CameraInfo, p["camera_info_topic"], self._info, 1)
            self.create_subscription(LaserScan, p["scan_topic"], self._scan, 5)
            subs = [message_filters.Subscriber(self, Image, p["rgb_topic"]),
                    message_filters.Subscriber(self, Image, p["depth_topic"])]
            if p["confidence_topic"]:
                subs.append(message_filters.Subscriber(self, Image, p["confidence_topic"]))
            self.sync = message_filters.ApproximateTimeSynchronizer(subs, 5, p["sync_slop"])
            self.sync.registerCallback(self._frame)
            self.pub_cloud = self.create_publisher(PointCloud2, p["cloud_topic"], 2)
            self.pub_clear = self.create_publisher(PointCloud2, p["clearing_topic"], 2)
            self.pub_kept = self.create_publisher(PointCloud2, p["kept_topic"], 2)
            self.pub_grid = self.create_publisher(OccupancyGrid, p["costmap_topic"], 2)
            self.pub_speed = None
            if p["speed_limit_topic"]:
                from nav2_msgs.msg import SpeedLimit

                self.SpeedLimit = SpeedLimit
                self.pub_speed = self.create_publisher(SpeedLimit, p["speed_limit_topic"], 2)
            self.PointCloud2, self.PointField, self.OccupancyGrid = \
                PointCloud2, PointField, OccupancyGrid
            self.decode = (raw_image, to_rgb, to_depth, to_confidence)
            self.pointcloud2, self.grid_fields = pointcloud2, grid_fields
            self.speed_limit_fields = speed_limit_fields
            self.RuntimeFrame, self.LidarSpec = RuntimeFrame, LidarSpec

        def _info(self, msg) -> None:
            self.K = np.asarray(msg.k, np.float64).reshape(3, 3)

        def _scan(self, msg) -> None:
            self.scan = msg

        def _lookup(self, target: str, source: str, stamp) -> np.ndarray | None:
            try:
                return _matrix(self.tf.lookup_transform(target, source, stamp))
            except Exception as e:  # noqa: BLE001 - tf2 raises several exception types
                self.get_logger().warn(f"no transform {target} <- {source}: {e}",
                                       throttle_duration_sec=5.0)
                return None

        def _frame(self, rgb_msg, depth_msg, conf_msg=None) -> None:
            if self.K is None:
                return
            raw, to_rgb_, to_depth_, to_conf_ = self.decode
            stamp = rclpy.time.Time.from_msg(depth_msg.header.stamp)
            pose = self._lookup(self.p["odom_frame"], self.p["base_frame"], stamp)
            if self.T_base_camera is None:
                self.T_base_camera = self._lookup(self.p["base_frame"],
                                                  depth_msg.header.frame_id, stamp)
            if pose is None or self.T_base_camera is None:
                return
            rgb = to_rgb_(*raw(rgb_msg, "sensor_msgs/msg/Image", "rgb"), "rgb")
            depth = to_depth_(*raw(depth_msg, "sensor_msgs/msg/Image", "depth"),
                              float(self.p["depth_scale"]), "depth")
            conf = None if conf_msg is None else to_conf_(
                *raw(conf_msg, "sensor_msgs/msg/Image", "confidence"), None, "confidence")
            scan = lidar = None
            if self.scan is not None:
                T_bl = self._lookup(self.p["base_frame"], self.scan.header.frame_id, stamp)
                if T_bl is not None:
                    s = self.scan
                    scan = np.asarray(s.ranges, np.float32)
                    lidar = self.LidarSpec(s.angle_min, s.angle_increment, s.range_min,
                                           s.range_max, T_bl)
            yaw = math.atan2(pose[1, 0], pose[0, 0])
            labels = None if self.semantics is None else self.semantics.frame_labels(
                rgb, depth, conf, self.pipe.cfg.validity).labels
            frame = self.RuntimeFrame(stamp.nanoseconds * 1e-9, (pose[0, 3], pose[1, 3], yaw),
                                      self.K, self.T_base_camera, rgb, depth, conf, scan, lidar,
                                      class_labels=labels)
            res = self.pipe.step(frame)
            self._publish(res, depth_msg.header.stamp, depth_msg.header.frame_id)

        def _cloud(self, points, stamp, frame_id):
            c = self.pointcloud2(in_camera_frame(points, self.T_base_camera), frame_id)
            cloud = self.PointCloud2()
            cloud.header.stamp, cloud.header.frame_id = stamp, frame_id
            cloud.height, cloud.width = 1, c["width"]
            cloud.fields = [self.PointField(name=f["name"], offset=f["offset"],
                                            datatype=f["datatype"], count=1)
                            for f in c["fields"]]
            cloud.is_bigendian, cloud.point_step, cloud.row_step = False, 12, c["row_step"]
            cloud.data, cloud.is_dense = c["data"], True
            return cloud

        def _publish(self, res, stamp, camera_frame) -> None:
            self.pub_cloud.publish(self._cloud(res.marking_cloud, stamp, camera_frame))
            self.pub_clear.publish(self._cloud(res.clearing_cloud, stamp, camera_frame))
            self.pub_kept.publish(self._cloud(res.kept_cloud, stamp, camera_frame))
            g = self.grid_fields(res.costmap, res.costmap_origin,
                                 self.pipe.cfg.costmap.resolution)
            grid = self.OccupancyGrid()
            grid.header.stamp, grid.header.frame_id = stamp, self.p["odom_frame"]
            grid.info.resolution, grid.info.width, grid.info.height = \
                g["resolution"], g["width"], g["height"]
            grid.info.origin.position.x, grid.info.origin.position.y = \
                g["origin_x"], g["origin_y"]
            grid.info.origin.orientation.w = 1.0
            grid.data = g["data"].tolist()
            self.pub_grid.publish(grid)
            if self.pub_speed is not None:
                msg = self.SpeedLimit(**self.speed_limit_fields(res.speed_limit))
                msg.header.stamp, msg.header.frame_id = stamp, self.p["base_frame"]
                self.pub_speed.publish(msg)

    return FusionNode


def main(argv: list[str] | None = None) -> int:
    try:
        import rclpy
    except ImportError:
        print("distill.runtime.ros_node needs a ROS 2 install (rclpy, message_filters, "
              "tf2_ros): source /opt/ros/<distro>/setup.bash first. Without ROS, replay "
              "recordings with `distill run` (it writes an mcap bag).", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    node = build_node()()
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
