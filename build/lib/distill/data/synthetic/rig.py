"""The simulated sensor rig: camera intrinsics and mounting, LiDAR mounting and beams.

Frames follow REP-103: the robot base is x forward, y left, z up; the camera optical frame
is x right, y down, z forward. The camera is pitched down by ``camera_pitch_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from distill.data.framestore import Camera, Lidar

# optical axes expressed in the base frame: x_opt = -y_base, y_opt = -z_base, z_opt = x_base
_R_BASE_OPTICAL = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], np.float64)


@dataclass
class RigConfig:
    width: int = 320
    height: int = 240
    hfov_deg: float = 75.0
    camera_x: float = 0.10  # metres ahead of the base origin
    camera_height: float = 0.35
    camera_pitch_deg: float = 5.0  # positive looks down
    lidar_x: float = 0.12
    lidar_height: float = 0.20
    lidar_fov_deg: float = 360.0
    lidar_increment_deg: float = 0.5
    lidar_range_min: float = 0.05
    lidar_range_max: float = 12.0
    lidar_range_noise: float = 0.01  # metres, 1 sigma
    lidar_min_signal: float = 0.004  # ir_albedo / range^2 below this gives no return


def camera(cfg: RigConfig) -> Camera:
    fx = (cfg.width / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
    return Camera(cfg.width, cfg.height, fx, fx, (cfg.width - 1) / 2, (cfg.height - 1) / 2)


def T_base_camera(cfg: RigConfig) -> np.ndarray:
    p = math.radians(cfg.camera_pitch_deg)
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    T = np.eye(4)
    T[:3, :3] = Ry @ _R_BASE_OPTICAL
    T[:3, 3] = (cfg.camera_x, 0.0, cfg.camera_height)
    return T


def T_base_lidar(cfg: RigConfig) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (cfg.lidar_x, 0.0, cfg.lidar_height)
    return T


def lidar(cfg: RigConfig) -> Lidar:
    inc = math.radians(cfg.lidar_increment_deg)
    n = int(round(cfg.lidar_fov_deg / cfg.lidar_increment_deg))
    if cfg.lidar_fov_deg < 360.0:
        n += 1
    a0 = -math.radians(cfg.lidar_fov_deg) / 2
    return Lidar(T_base_lidar(cfg), a0, a0 + inc * (n - 1), inc, cfg.lidar_range_min,
                 cfg.lidar_range_max)


def pixel_rays(cam: Camera) -> np.ndarray:
    """(H, W, 3) float32 unit ray directions in the optical frame, one per pixel centre."""
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1)
    return (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)


def T_world_base(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = (x, y)
    return T
