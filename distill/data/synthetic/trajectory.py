"""Robot trajectories: constant-speed driving along a scene's path, sampled at the frame rate.

An open path is driven there and back; a closed path is driven round. The heading looks
ahead along the path (smooth turns) and a small lateral sway makes views less repetitive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.core.errors import InputError


@dataclass
class TrajectoryConfig:
    speed: float = 0.6  # m/s
    lookahead: float = 0.6  # metres ahead the heading aims at
    sway: float = 0.08  # lateral sway amplitude, metres
    sway_period: float = 7.0  # seconds
    yaw_jitter: float = 0.08  # heading oscillation amplitude, radians
    start_fraction: float | None = None  # where along the path to start (None: from seed)


def _resample(path: np.ndarray, loop: bool) -> tuple[np.ndarray, np.ndarray]:
    pts = np.concatenate([path, path[:1]]) if loop else path
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return pts, s


def _at(pts: np.ndarray, s: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])], -1)


def poses(path: np.ndarray, loop: bool, times: np.ndarray, cfg: TrajectoryConfig,
          rng: np.random.Generator) -> np.ndarray:
    """(N, 3) robot poses x, y, yaw at the given times (seconds)."""
    pts, s = _resample(np.asarray(path, np.float64), loop)
    total = float(s[-1])
    if total < 1e-6:
        raise InputError("scene path has zero length")
    start = rng.uniform(0, 1) if cfg.start_fraction is None else cfg.start_fraction
    dist = start * total + cfg.speed * np.asarray(times, np.float64)
    if loop:
        q = dist % total
        ahead = (q + cfg.lookahead) % total
        direction = np.ones_like(q)
    else:
        period = 2 * total
        r = dist % period
        forward = r < total
        q = np.where(forward, r, period - r)
        direction = np.where(forward, 1.0, -1.0)
        ahead = np.clip(q + direction * cfg.lookahead, 0, total)
    p, pa = _at(pts, s, q), _at(pts, s, ahead)
    d = pa - p
    # at the turning points of an open path, look along the travel direction
    tangent = _at(pts, s, np.clip(q + 1e-3, 0, total)) - _at(pts, s, np.clip(q - 1e-3, 0, total))
    tangent *= direction[:, None]
    small = np.linalg.norm(d, axis=1) < 1e-3
    d[small] = tangent[small]
    yaw = np.arctan2(d[:, 1], d[:, 0])
    phase = rng.uniform(0, 2 * np.pi, 2)
    t = np.asarray(times, np.float64)
    lateral = cfg.sway * np.sin(2 * np.pi * t / cfg.sway_period + phase[0])
    normal = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
    p = p + lateral[:, None] * normal
    yaw = yaw + cfg.yaw_jitter * np.sin(2 * np.pi * t / (0.7 * cfg.sway_period) + phase[1])
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return np.concatenate([p, yaw[:, None]], -1).astype(np.float64)
