"""A differential-drive robot with velocity and acceleration limits and a circular footprint.

State ``(x, y, yaw, v, w)``: pose in the world and the current linear / angular velocity.
A command ``(v_cmd, w_cmd)`` is clipped to the velocity limits and approached within the
acceleration limits over one step ``dt``; the pose then moves with the new velocities
(unicycle, midpoint heading). :func:`step` works on NumPy arrays and torch tensors of any
batch shape, so the simulated robot and the controller's rollouts share one model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from distill.core.errors import InputError


@dataclass
class RobotConfig:
    radius: float = 0.2          # circular footprint (m)
    v_max: float = 0.6           # m/s forward
    v_min: float = -0.2          # m/s (reverse, for recovery)
    w_max: float = 1.5           # rad/s
    a_max: float = 1.0           # m/s^2
    alpha_max: float = 3.0       # rad/s^2

    def __post_init__(self) -> None:
        for k in ("radius", "v_max", "w_max", "a_max", "alpha_max"):
            if not getattr(self, k) > 0:
                raise InputError(f"robot.{k} must be > 0, got {getattr(self, k)}")
        if not self.v_min <= 0:
            raise InputError(f"robot.v_min must be <= 0, got {self.v_min}")


def _clip(a: Any, lo: Any, hi: Any) -> Any:
    if isinstance(a, np.ndarray) or np.isscalar(a):
        return np.clip(a, lo, hi)
    return a.clamp(lo, hi)


def step(state: Any, cmd: Any, dt: float, cfg: RobotConfig) -> Any:
    """The state after ``dt`` seconds of command ``cmd``; ``state[..., 5]``, ``cmd[..., 2]``."""
    lib = np if isinstance(state, np.ndarray) else _torch()
    x, y, yaw, v, w = (state[..., i] for i in range(5))
    v_cmd = _clip(cmd[..., 0], cfg.v_min, cfg.v_max)
    w_cmd = _clip(cmd[..., 1], -cfg.w_max, cfg.w_max)
    dv, dw = cfg.a_max * dt, cfg.alpha_max * dt
    v2 = v + _clip(v_cmd - v, -dv, dv)
    w2 = w + _clip(w_cmd - w, -dw, dw)
    mid = yaw + 0.5 * w2 * dt
    x2 = x + v2 * dt * lib.cos(mid)
    y2 = y + v2 * dt * lib.sin(mid)
    yaw2 = lib.arctan2(lib.sin(yaw + w2 * dt), lib.cos(yaw + w2 * dt))   # wrapped to (-pi, pi]
    return lib.stack([x2, y2, yaw2, v2, w2], -1)


def _torch():
    import torch

    return torch
