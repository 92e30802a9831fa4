"""Converters from real data (NYU Depth V2, ROS bags, LILocBench) into the frame store.

Each converter module has a library function (``convert_nyu``, ``convert_rosbag``,
``convert_lilocbench``) returning a :class:`ConvertReport`, and ``run(cfg) -> int`` for the
CLI. This module holds what they share: the report (every dropped or unmatched frame and
message counted by reason), config checks, quaternion yaw, and the depth-to-rgb size check.
The heavy readers (h5py, rosbags) are imported only by the converter that needs them.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from omegaconf import DictConfig, OmegaConf

from distill.config import ConfigError
from distill.data.framestore import Camera

REPORT_FILE = "convert_report.json"


# --------------------------------------------------------------------------- report


@dataclass
class ConvertReport:
    """What a conversion wrote, dropped and left unmatched, each count keyed by a reason.

    ``dropped`` counts reference frames (rgb images) that were not written; ``streams``
    counts, per input stream (topic or folder), what happened to its messages; ``counts``
    holds other counted events (degraded modes, class statistics); ``notes`` are sentences
    about configuration choices a reader should know (defaults used, sizes scaled).
    """

    converter: str
    source: str
    out: str
    sequences: dict[str, int] = field(default_factory=dict)
    dropped: Counter[str] = field(default_factory=Counter)
    streams: dict[str, Counter[str]] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)

    @property
    def frames_written(self) -> int:
        return sum(self.sequences.values())

    def stream(self, name: str) -> Counter[str]:
        return self.streams.setdefault(name, Counter())

    def to_dict(self) -> dict[str, Any]:
        return {
            "converter": self.converter,
            "source": self.source,
            "out": self.out,
            "frames_written": self.frames_written,
            "sequences": dict(sorted(self.sequences.items())),
            "frames_dropped": dict(sorted(self.dropped.items())),
            "frames_dropped_total": sum(self.dropped.values()),
            "streams": {k: dict(sorted(v.items())) for k, v in sorted(self.streams.items())},
            "counts": dict(sorted(self.counts.items())),
            "notes": list(self.notes),
        }

    def write_json(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    def table(self) -> str:
        """A short table for people: frames written, dropped by reason, stream fates."""
        lines = [f"convert-{self.converter}: {self.source} -> {self.out}",
                 f"  frames written      {self.frames_written:>8}"]
        for seq, n in sorted(self.sequences.items()):
            lines.append(f"    {seq:<32}{n:>8}")
        lines.append(f"  frames dropped      {sum(self.dropped.values()):>8}")
        for reason, n in sorted(self.dropped.items()):
            lines.append(f"    {reason:<32}{n:>8}")
        if self.streams:
            keys = sorted({k for c in self.streams.values() for k in c})
            width = max(len(s) for s in self.streams) + 2
            lines.append("  streams".ljust(width + 4) + "".join(f"{k:>13}" for k in keys))
            for name, c in sorted(self.streams.items()):
                lines.append(f"    {name:<{width}}" + "".join(f"{c.get(k, 0):>13}" for k in keys))
        if self.counts:
            lines.append("  counts")
            for key, n in sorted(self.counts.items()):
                lines.append(f"    {key:<32}{n:>8}")
        for note in self.notes:
            lines.append(f"  note: {note}")
        return "\n".join(lines)


# --------------------------------------------------------------------------- config


def check_required(cfg: DictConfig, keys: tuple[str, ...], where: str) -> None:
    """Raise a ConfigError naming every required key (dotted for nested) left at ``???``."""
    missing = []
    for key in keys:
        *parents, last = key.split(".")
        node = OmegaConf.select(cfg, ".".join(parents)) if parents else cfg
        present = isinstance(node, DictConfig) and last in node
        if not present or OmegaConf.is_missing(node, last):
            missing.append(key)
    if missing:
        how = " ".join(f"{k}=..." for k in missing)
        raise ConfigError(f"{where}: required keys {missing} are not set (pass {how})")


def options_dict(cfg: DictConfig, drop: tuple[str, ...]) -> dict[str, Any]:
    """The config as a plain dict without the path keys in ``drop``."""
    d = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(d, dict)
    return {k: v for k, v in d.items() if k not in drop}


def skew_ns(max_skew_ms: dict[str, float], key: str, where: str) -> int:
    if key not in max_skew_ms:
        raise ConfigError(f"{where}: max_skew_ms needs an entry '{key}' (milliseconds)")
    value = float(max_skew_ms[key])
    if not value >= 0:
        raise ConfigError(f"{where}: max_skew_ms.{key} must be >= 0, got {value}")
    return int(round(value * 1e6))


def as_matrix(value: Any, where: str) -> np.ndarray:
    """A 4x4 extrinsic from config (16 numbers or 4 rows); None gives the identity."""
    if value is None:
        return np.eye(4)
    try:
        m = np.asarray(value, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: expected a 4x4 matrix (16 numbers), got {value!r}") from e
    if not np.allclose(m[3], [0, 0, 0, 1]):
        raise ConfigError(f"{where}: the last row of a rigid transform must be [0, 0, 0, 1]")
    return m


# --------------------------------------------------------------------------- geometry


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading about +z (radians) of the rotation given by a unit quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of a quaternion (normalised first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0:
        raise ValueError("zero-length quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def scale_camera(cam: Camera, width: int, height: int) -> Camera:
    """Intrinsics of the same camera resampled to width x height (pixel-centre convention)."""
    sx, sy = width / cam.width, height / cam.height
    return Camera(width, height, cam.fx * sx, cam.fy * sy,
                  (cam.cx + 0.5) * sx - 0.5, (cam.cy + 0.5) * sy - 0.5)


def target_size(resize_to: Any, rgb_hw: tuple[int, int], depth_hw: tuple[int, int],
                where: str) -> tuple[int, int]:
    """Output (H, W): rgb and depth must agree unless ``resize_to`` is rgb, depth or [H, W].

    Resizing only resamples; it assumes the depth is already registered to the colour
    camera (same field of view, e.g. an aligned/registered depth stream).
    """
    if resize_to is None:
        if tuple(rgb_hw) != tuple(depth_hw):
            raise ValueError(
                f"{where}: depth is {depth_hw[1]}x{depth_hw[0]} but rgb is "
                f"{rgb_hw[1]}x{rgb_hw[0]}; depth must be registered to rgb. If it is registered "
                f"at another resolution set resize_to=rgb, resize_to=depth or resize_to=[H,W]")
        return tuple(rgb_hw)  # type: ignore[return-value]
    if resize_to == "rgb":
        return tuple(rgb_hw)  # type: ignore[return-value]
    if resize_to == "depth":
        return tuple(depth_hw)  # type: ignore[return-value]
    try:
        h, w = (int(v) for v in resize_to)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: resize_to must be null, rgb, depth or [H, W]; "
                          f"got {resize_to!r}") from None
    if h <= 0 or w <= 0:
        raise ConfigError(f"{where}: resize_to sizes must be positive, got {resize_to!r}")
    return h, w


def resize_rgb(rgb: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Colour resampled with area averaging (the right filter when shrinking)."""
    if rgb.shape[:2] == tuple(hw):
        return rgb
    return cv2.resize(rgb, (hw[1], hw[0]), interpolation=cv2.INTER_AREA)


def resize_nearest(img: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Depth / confidence resampled by nearest neighbour (never mixes valid and invalid)."""
    if img.shape[:2] == tuple(hw):
        return img
    return cv2.resize(img, (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST)
