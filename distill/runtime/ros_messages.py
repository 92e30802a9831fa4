"""ROS 2 messages in and out of the runtime, shared by the bag sink, the ROS 2 node and the
bag converter.

In: image messages (``sensor_msgs/Image`` and ``CompressedImage``) decoded to RGB, depth in
metres and confidence in [0, 1], and quaternions as rotation matrices; a message that cannot
be decoded raises :class:`MessageError` naming the message and the field. Out:
built with a ``rosbags`` typestore (ROS 2 Humble), so no ROS install is needed to write
them: fused depth as ``sensor_msgs/Image`` (32FC1 metres, NaN where there is no depth, as
depth_image_proc reads it), the obstacle cloud as ``sensor_msgs/PointCloud2`` (xyz float32,
point_step 12) and the costmap as ``nav_msgs/OccupancyGrid`` (Nav2's cost -> occupancy
mapping, row-major from cell (0, 0), origin at the corner of that cell).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from distill.core.errors import InputError
from distill.core.validity import clean_depth
from distill.runtime.backproject import pointcloud2
from distill.runtime.costmap import to_occupancy_grid

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"


class MessageError(InputError):
    """A message that cannot be decoded (the text names the message and the field)."""


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of a quaternion (normalised first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0:
        raise InputError("zero-length quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# encoding -> (numpy dtype, channels)
_ENCODINGS = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "rgba8": (np.uint8, 4),
              "bgra8": (np.uint8, 4), "mono8": (np.uint8, 1), "8UC1": (np.uint8, 1),
              "8UC3": (np.uint8, 3), "mono16": (np.uint16, 1), "16UC1": (np.uint16, 1),
              "32FC1": (np.float32, 1)}
_RGB_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC3")
_DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
_CONF_ENCODINGS = ("8UC1", "mono8", "16UC1", "mono16", "32FC1")
_CONF_RANGE = {np.dtype(np.uint8): (0.0, 255.0), np.dtype(np.uint16): (0.0, 65535.0),
               np.dtype(np.float32): (0.0, 1.0)}


def raw_image(msg: Any, msgtype: str, where: str) -> tuple[np.ndarray, str]:
    """(array (H, W) or (H, W, C) in its encoding's dtype, encoding) of an image message."""
    if msgtype == COMPRESSED_IMAGE:
        return decode_compressed(msg, where)
    enc = str(msg.encoding)
    if enc not in _ENCODINGS:
        raise MessageError(f"{where}: field 'encoding' is {enc!r}, expected one of "
                              f"{sorted(_ENCODINGS)}")
    dtype, ch = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * ch * np.dtype(dtype).itemsize
    buf = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if step < row or buf.size < h * step:
        raise MessageError(f"{where}: {buf.size} data bytes with step {step} do not hold "
                              f"{h}x{w} {enc} pixels ({row} bytes per row expected)")
    rows = buf[: h * step].reshape(h, step)[:, :row].copy()
    order = ">" if msg.is_bigendian else "<"
    arr = rows.view(np.dtype(dtype).newbyteorder(order)).reshape(h, w, ch)
    arr = arr.astype(np.dtype(dtype).newbyteorder("="))
    return (arr[..., 0] if ch == 1 else arr), enc


def decode_compressed(msg: Any, where: str) -> tuple[np.ndarray, str]:
    fmt = str(msg.format)
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    if "compresseddepth" in fmt.lower().replace(" ", ""):
        if fmt.strip().startswith("32FC1"):
            raise MessageError(f"{where}: compressedDepth 32FC1 (quantised inverse depth) "
                                  f"is not supported; record 16UC1 or raw 32FC1 depth")
        data = data[12:]  # compressed_depth_image_transport's 12-byte config header
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise MessageError(f"{where}: CompressedImage (format {fmt!r}) could not be decoded")
    if img.ndim == 2:
        return img, ("mono16" if img.dtype == np.uint16 else "mono8")
    if img.dtype != np.uint8:
        raise MessageError(f"{where}: CompressedImage decodes to {img.dtype} colour, "
                              f"expected 8-bit")
    return img, ("bgra8" if img.shape[2] == 4 else "bgr8")  # OpenCV decodes to BGR


def to_rgb(arr: np.ndarray, enc: str, where: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a decoded image."""
    if enc not in _RGB_ENCODINGS:
        raise MessageError(f"{where}: rgb encoding {enc!r}, expected one of "
                              f"{list(_RGB_ENCODINGS)} (or a jpeg/png CompressedImage)")
    if enc in ("mono8",):
        return np.repeat(arr[..., None], 3, axis=2)
    if enc in ("bgr8", "bgra8", "8UC3"):
        return np.ascontiguousarray(arr[..., 2::-1])
    return np.ascontiguousarray(arr[..., :3])


def to_depth(arr: np.ndarray, enc: str, depth_scale: float, where: str) -> np.ndarray:
    """(H, W) float32 metres, 0 = invalid (16-bit: 0 invalid; float: NaN, inf, <= 0)."""
    if enc in ("16UC1", "mono16"):
        return clean_depth(arr.astype(np.float32) * np.float32(depth_scale))
    if enc == "32FC1":
        return clean_depth(arr)
    raise MessageError(f"{where}: depth encoding {enc!r}, expected one of "
                          f"{list(_DEPTH_ENCODINGS)} (16-bit millimetres or float metres)")


def to_confidence(arr: np.ndarray, enc: str, value_range: list[float] | None,
                  where: str) -> np.ndarray:
    """(H, W) float32 in [0, 1]: clip((v - low) / (high - low)); default range by dtype."""
    if enc not in _CONF_ENCODINGS:
        raise MessageError(f"{where}: confidence encoding {enc!r}, expected one of "
                              f"{list(_CONF_ENCODINGS)}")
    low, high = value_range if value_range is not None else _CONF_RANGE[arr.dtype]
    v = np.nan_to_num(arr.astype(np.float32), nan=low)
    return np.clip((v - np.float32(low)) / np.float32(high - low), 0, 1).astype(np.float32)



def matrix_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a 3x3 rotation (the inverse of :func:`quaternion_matrix`)."""
    R = np.asarray(R, np.float64)
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    return x, y, z, w


def pose_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """4x4 base -> odom transform of a planar pose."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


def image_fields(depth: np.ndarray) -> dict[str, Any]:
    """sensor_msgs/Image fields of fused depth: 32FC1 metres, NaN where there is none."""
    d = np.where(depth > 0, depth, np.nan).astype("<f4")
    h, w = d.shape
    return {"height": h, "width": w, "encoding": "32FC1", "is_bigendian": 0, "step": 4 * w,
            "data": d.view(np.uint8).reshape(-1)}


def grid_fields(costs: np.ndarray, origin_xy: tuple[float, float], resolution: float
                ) -> dict[str, Any]:
    """nav_msgs/OccupancyGrid fields (info flattened: resolution, width, height, origin)."""
    h, w = costs.shape
    return {"resolution": float(resolution), "width": w, "height": h,
            "origin_x": float(origin_xy[0]), "origin_y": float(origin_xy[1]),
            "data": to_occupancy_grid(costs).reshape(-1)}


class RosMessages:
    def __init__(self, typestore: Any = None):
        if typestore is None:
            from rosbags.typesys import Stores, get_typestore

            typestore = get_typestore(Stores.ROS2_HUMBLE)
        self.ts = typestore
        self.T = typestore.types

    def header(self, stamp_s: float, frame_id: str):
        sec, nsec = divmod(int(round(stamp_s * 1e9)), 1_000_000_000)
        return self.T["std_msgs/msg/Header"](
            stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            frame_id=frame_id)

    def depth_image(self, depth: np.ndarray, stamp_s: float, frame_id: str = "camera"):
        return self.T["sensor_msgs/msg/Image"](header=self.header(stamp_s, frame_id),
                                               **image_fields(depth))

    def cloud(self, points: np.ndarray, stamp_s: float, frame_id: str = "base_link"):
        c = pointcloud2(points, frame_id)
        fields = [self.T["sensor_msgs/msg/PointField"](name=f["name"], offset=f["offset"],
                                                        datatype=f["datatype"], count=1)
                  for f in c["fields"]]
        return self.T["sensor_msgs/msg/PointCloud2"](
            header=self.header(stamp_s, frame_id), height=1, width=c["width"], fields=fields,
            is_bigendian=False, point_step=12, row_step=c["row_step"],
            data=np.frombuffer(c["data"], np.uint8), is_dense=True)

    def transform(self, T: np.ndarray, stamp_s: float, parent: str, child: str):
        """geometry_msgs/TransformStamped of ``T`` (child -> parent)."""
        G = "geometry_msgs/msg/"
        q = matrix_quaternion(np.asarray(T)[:3, :3])
        t = np.asarray(T, np.float64)[:3, 3]
        return self.T[G + "TransformStamped"](
            header=self.header(stamp_s, parent), child_frame_id=child,
            transform=self.T[G + "Transform"](
                translation=self.T[G + "Vector3"](x=float(t[0]), y=float(t[1]), z=float(t[2])),
                rotation=self.T[G + "Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))

    def tf(self, transforms: list[Any]):
        return self.T["tf2_msgs/msg/TFMessage"](transforms=transforms)

    def scan(self, ranges: np.ndarray, lidar: Any, stamp_s: float, frame_id: str = "laser"):
        """sensor_msgs/LaserScan of ``ranges`` (m; +inf: no return) and a
        :class:`~distill.runtime.pipeline.LidarSpec`."""
        r = np.asarray(ranges, np.float32).reshape(-1)
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(stamp_s, frame_id), angle_min=float(lidar.angle_min),
            angle_max=float(lidar.angle_min + lidar.angle_increment * max(len(r) - 1, 0)),
            angle_increment=float(lidar.angle_increment), time_increment=0.0, scan_time=0.0,
            range_min=float(lidar.range_min), range_max=float(lidar.range_max), ranges=r,
            intensities=np.zeros(0, np.float32))

    def occupancy_grid(self, costs: np.ndarray, origin_xy: tuple[float, float],
                       resolution: float, stamp_s: float, frame_id: str = "map"):
        g = grid_fields(costs, origin_xy, resolution)
        G = "geometry_msgs/msg/"
        origin = self.T[G + "Pose"](
            position=self.T[G + "Point"](x=g["origin_x"], y=g["origin_y"], z=0.0),
            orientation=self.T[G + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
        sec, nsec = divmod(int(round(stamp_s * 1e9)), 1_000_000_000)
        info = self.T["nav_msgs/msg/MapMetaData"](
            map_load_time=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            resolution=g["resolution"], width=g["width"], height=g["height"], origin=origin)
        return self.T["nav_msgs/msg/OccupancyGrid"](
            header=self.header(stamp_s, frame_id), info=info, data=g["data"])


class BagSink:
    """An mcap (or sqlite3) ROS 2 bag of the runtime's outputs, one topic set per
    configuration: ``/<ns>/fused_depth``, ``/<ns>/obstacles`` (the marking cloud),
    ``/<ns>/clearing`` (the clearing cloud), ``/<ns>/kept`` (the marks no ray clears),
    ``/<ns>/costmap``, where ``<ns>`` is the
    configuration's name in lower case with ``+`` as ``_`` (``/l_d/...``). The clouds are in
    the depth camera's frame (``camera``; :mod:`distill.runtime.observation_clouds`).

    :meth:`write_frame` adds what Nav2 would read from the robot itself, once per frame:
    ``/tf`` (odom -> base_link), ``/tf_static`` (base_link -> camera and -> laser, at the
    first frame) and ``/scan``, so that the bag alone feeds a Nav2 obstacle layer."""

    FRAMES = {"odom": "odom", "base": "base_link", "camera": "camera", "laser": "laser"}

    def __init__(self, path, storage: str = "mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.msgs = RosMessages()
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.conns: dict[str, Any] = {}
        self.count = 0
        self.T_base_camera: np.ndarray | None = None

    def _write(self, topic: str, msg: Any, stamp_s: float) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.writer.add_connection(topic, msg.__msgtype__,
                                                           typestore=self.msgs.ts)
        self.writer.write(self.conns[topic], int(round(stamp_s * 1e9)),
                          self.msgs.ts.serialize_cdr(msg, msg.__msgtype__))
        self.count += 1

    def write_frame(self, frame: Any) -> None:
        """The frame's pose, mountings and scan (a :class:`~.pipeline.RuntimeFrame`)."""
        F, m, t = self.FRAMES, self.msgs, frame.stamp_s
        if self.T_base_camera is None:
            static = [m.transform(frame.T_base_camera, t, F["base"], F["camera"])]
            if frame.lidar is not None:
                static.append(m.transform(frame.lidar.T_base_lidar, t, F["base"], F["laser"]))
            self._write("/tf_static", m.tf(static), t)
        self.T_base_camera = np.asarray(frame.T_base_camera, np.float64)
        self._write("/tf", m.tf([m.transform(pose_matrix(*frame.pose), t, F["odom"],
                                             F["base"])]), t)
        if frame.scan is not None and frame.lidar is not None:
            self._write("/scan", m.scan(frame.scan, frame.lidar, t, F["laser"]), t)

    def write(self, name: str, result: Any, resolution: float) -> None:
        from distill.runtime.observation_clouds import in_camera_frame

        if self.T_base_camera is None:
            raise InputError("BagSink.write: call write_frame(frame) first (the clouds go "
                             "out in the camera frame)")
        ns = "/" + name.replace("+", "_").lower()
        t, cam = result.stamp_s, self.FRAMES["camera"]
        if result.fused is not None:
            self._write(f"{ns}/fused_depth", self.msgs.depth_image(result.fused, t, cam), t)
        for topic, pts in (("obstacles", result.marking_cloud),
                           ("clearing", result.clearing_cloud), ("kept", result.kept_cloud)):
            self._write(f"{ns}/{topic}", self.msgs.cloud(
                in_camera_frame(pts, self.T_base_camera), t, cam), t)
        self._write(f"{ns}/costmap", self.msgs.occupancy_grid(result.costmap,
                                                              result.costmap_origin,
                                                              resolution, t,
                                                              self.FRAMES["odom"]), t)

    def close(self) -> None:
        self.writer.close()


SPEED_LIMIT_STOP_PERCENT = 1.0   # the least limit Nav2's SpeedLimit can say (0 means none)


def speed_limit_fields(limit: float) -> dict[str, Any]:
    """The supervisor's limit (a fraction of the top speed) as ``nav2_msgs/SpeedLimit``
    fields: a percentage, where Nav2's controller server reads 0.0 as *no limit*. A limit
    of 1 is therefore 0.0, and a stop is the least percentage,
    :data:`SPEED_LIMIT_STOP_PERCENT`: the message cannot stop the robot outright, so a stop
    that must hold needs Nav2's collision monitor or the robot's own stop input too."""
    limit = float(limit)
    if not 0.0 <= limit <= 1.0:
        raise ValueError(f"speed limit must be a fraction in [0, 1], got {limit}")
    pct = 0.0 if limit >= 1.0 else max(100.0 * limit, SPEED_LIMIT_STOP_PERCENT)
    return {"percentage": True, "speed_limit": pct}
