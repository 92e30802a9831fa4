"""Runtime results as ROS 2 messages, shared by the bag sink and the ROS 2 node.

Built with a ``rosbags`` typestore (ROS 2 Humble), so no ROS install is needed to write
them: fused depth as ``sensor_msgs/Image`` (32FC1 metres, NaN where there is no depth, as
depth_image_proc reads it), the obstacle cloud as ``sensor_msgs/PointCloud2`` (xyz float32,
point_step 12) and the costmap as ``nav_msgs/OccupancyGrid`` (Nav2's cost -> occupancy
mapping, row-major from cell (0, 0), origin at the corner of that cell).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from distill.runtime.backproject import pointcloud2
from distill.runtime.costmap import to_occupancy_grid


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
    configuration: ``/<config>/fused_depth``, ``/<config>/obstacles``, ``/<config>/costmap``."""

    def __init__(self, path, storage: str = "mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.msgs = RosMessages()
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.conns: dict[str, Any] = {}
        self.count = 0

    def _write(self, topic: str, msg: Any, stamp_s: float) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.writer.add_connection(topic, msg.__msgtype__,
                                                           typestore=self.msgs.ts)
        self.writer.write(self.conns[topic], int(round(stamp_s * 1e9)),
                          self.msgs.ts.serialize_cdr(msg, msg.__msgtype__))
        self.count += 1

    def write(self, name: str, result: Any, resolution: float) -> None:
        ns = "/" + name.replace("+", "_").lower()
        t = result.stamp_s
        if result.fused is not None:
            self._write(f"{ns}/fused_depth", self.msgs.depth_image(result.fused, t), t)
        self._write(f"{ns}/obstacles", self.msgs.cloud(result.cloud, t), t)
        self._write(f"{ns}/costmap", self.msgs.occupancy_grid(result.costmap,
                                                              result.costmap_origin,
                                                              resolution, t), t)

    def close(self) -> None:
        self.writer.close()
