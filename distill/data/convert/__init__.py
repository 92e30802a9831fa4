"""Converters from real data (NYU Depth V2, ROS bags, LILocBench) into the frame store.

Each converter module has a library function (``convert_nyu``, ``convert_rosbag``,
``convert_lilocbench``) returning a :class:`ConvertReport`, and ``run(cfg) -> int`` for the
CLI. This module holds what they share: the report (every dropped or unmatched frame and
message counted by reason), config checks, frame thinning, intrinsics parsing, quaternion
yaw, and the depth-to-rgb size check; resampling lives in :mod:`distill.data.resize`.
The heavy readers (h5py, rosbags) are imported only by the converter that needs them.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from omegaconf import DictConfig, OmegaConf

from distill.config import ConfigError
from distill.core.errors import InputError
from distill.data.framestore import Camera, FrameStoreError

T = TypeVar("T")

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


def check_common_options(where: str, on_error: str, every_n: Any, max_frames: Any = None,
                         depth_scale: Any = None) -> None:
    """The options every converter shares: on_error, every_n, max_frames, depth_scale."""
    if on_error not in ("raise", "skip"):
        raise ConfigError(f"{where}: on_error must be raise or skip, got {on_error!r}")
    if not (isinstance(every_n, int) and not isinstance(every_n, bool) and every_n >= 1):
        raise ConfigError(f"{where}: every_n must be an integer >= 1, got {every_n!r}")
    if max_frames is not None and not (isinstance(max_frames, int)
                                       and not isinstance(max_frames, bool) and max_frames >= 1):
        raise ConfigError(f"{where}: max_frames must be null or an integer >= 1, "
                          f"got {max_frames!r}")
    if depth_scale is not None:
        try:
            ok = float(depth_scale) > 0 and math.isfinite(float(depth_scale))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigError(f"{where}: depth_scale (metres per depth unit) must be a "
                              f"positive number, got {depth_scale!r}")


def thin_frames(frames: list[T], every_n: int, max_frames: int | None,
                report: ConvertReport) -> list[T]:
    """Every ``every_n``-th frame, then at most ``max_frames``; the rest counted as dropped
    ``every_n`` / ``max_frames`` in ``report``."""
    chosen = frames[:: int(every_n)]
    if len(chosen) < len(frames):
        report.dropped["every_n"] += len(frames) - len(chosen)
    if max_frames is not None and len(chosen) > int(max_frames):
        report.dropped["max_frames"] += len(chosen) - int(max_frames)
        chosen = chosen[: int(max_frames)]
    return chosen


# --------------------------------------------------------------------------- intrinsics

_K_KEYS = ("K", "k", "camera_matrix")


def camera_from_intrinsics(values: Any, where: str, size_hw: tuple[int, int] | None = None,
                           error: type[Exception] = FrameStoreError, hint: str = "",
                           notes: list[str] | None = None) -> Camera:
    """A :class:`Camera` from a mapping of intrinsics (config, YAML file or CameraInfo).

    Accepted: ``fx, fy, cx, cy``, or ``K`` / ``k`` / ``camera_matrix`` as 9 numbers, 3x3
    rows or ``{rows, cols, data}`` (ROS camera_calibration / OpenCV), with the image size
    from ``width``/``height`` (or ``image_width``/``image_height``). ``size_hw`` is the size
    of the images they must describe: it fills a missing size (noted in ``notes``), and a
    different size is an error. Errors are ``error`` naming ``where``, ending with ``hint``.
    """
    tail = f"; {hint}" if hint else ""
    if not isinstance(values, Mapping):
        raise error(f"{where}: expected a mapping with fx, fy, cx, cy or K, got {values!r}{tail}")
    try:
        if all(n in values for n in ("fx", "fy", "cx", "cy")):
            fx, fy, cx, cy = (float(values[n]) for n in ("fx", "fy", "cx", "cy"))
        else:
            raw = next((values[n] for n in _K_KEYS if n in values), None)
            if raw is None:
                raise KeyError("fx/fy/cx/cy or K")
            if isinstance(raw, Mapping):
                raw = raw["data"]
            K = np.asarray(raw, np.float64).reshape(3, 3)
            fx, fy, cx, cy = (float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
        w = values.get("width", values.get("image_width"))
        h = values.get("height", values.get("image_height"))
        size = None if w is None or h is None else (int(h), int(w))
    except (KeyError, TypeError, ValueError) as e:
        raise error(f"{where}: expected fx, fy, cx, cy or K (9 numbers) with optional width, "
                    f"height; got keys {sorted(map(str, values))} ({e}){tail}") from e
    if not (fx > 0 and fy > 0 and all(map(math.isfinite, (fx, fy, cx, cy)))):
        raise error(f"{where}: focal lengths must be positive and all intrinsics finite, got "
                    f"fx={fx}, fy={fy}, cx={cx}, cy={cy} (uncalibrated camera?){tail}")
    if size is None:
        if size_hw is None:
            raise error(f"{where}: width and height are missing{tail}")
        size = (int(size_hw[0]), int(size_hw[1]))
        if notes is not None:
            notes.append(f"{where}: no width/height; the image size {size[1]}x{size[0]} "
                         f"is used")
    elif size_hw is not None and size != tuple(size_hw):
        raise error(f"{where}: intrinsics are for {size[1]}x{size[0]} but the images are "
                    f"{size_hw[1]}x{size_hw[0]}{tail}")
    if size[0] <= 0 or size[1] <= 0:
        raise error(f"{where}: width and height must be positive, got {size[1]}x{size[0]}{tail}")
    return Camera(size[1], size[0], fx, fy, cx, cy)


# --------------------------------------------------------------------------- geometry


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading about +z (radians) of the rotation given by a unit quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def target_size(resize_to: Any, rgb_hw: tuple[int, int], depth_hw: tuple[int, int],
                where: str) -> tuple[int, int]:
    """Output (H, W): rgb and depth must agree unless ``resize_to`` is rgb, depth or [H, W].

    Resizing only resamples; it assumes the depth is already registered to the colour
    camera (same field of view, e.g. an aligned/registered depth stream).
    """
    if resize_to is None:
        if tuple(rgb_hw) != tuple(depth_hw):
            raise InputError(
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
