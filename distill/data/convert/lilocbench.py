"""LILocBench sequence folders -> frame store.

Layout of one sequence (e.g. ``dynamics_0``)::

    camera_<name>/color/images/<sec>.<nsec>.png   8-bit colour (RealSense)
    camera_<name>/depth/images/<sec>.<nsec>.png   uint16 depth, x depth_scale -> metres
    camera_<name>/intrinsics.yaml                 (or the file named by ``intrinsics``)
    <poses file>                                  TUM: timestamp tx ty tz qx qy qz qw

Each camera becomes one sequence named after its folder. Colour is the reference stream;
depth is matched to it by nearest stamp (file names) within ``max_skew_ms.depth`` and the
ground-truth pose within ``max_skew_ms.pose``. There is no confidence stream: conf = 1 where
the depth is valid (non-zero), else 0. Scans live in the benchmark's ROS1 bags: convert
those with ``distill data convert-rosbag``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from omegaconf import DictConfig
from tqdm import tqdm

from distill.config import ConfigError, to_dataclass
from distill.core.errors import InputError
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
from distill.data.convert.sync import match_nearest
from distill.data.depth import clean_depth
from distill.data.framestore import Camera, FrameStoreError, FrameStoreWriter, StoreMeta, read_image
from distill.data.resize import resize_image, resize_nearest, scale_camera

_STAMP = re.compile(r"^\d+(\.\d+)?$")
_COLOR_EXT = (".png", ".jpg", ".jpeg")
_INTRINSICS_NAMES = ("intrinsics.yaml", "intrinsics.yml", "camera_info.yaml",
                     "color/intrinsics.yaml", "color/intrinsics.yml", "color/camera_info.yaml")


@dataclass
class LilocOptions:
    """Options of :func:`convert_lilocbench` (``conf/convert_lilocbench.yaml`` minus paths)."""

    name: str | None = None            # dataset name; None: the sequence folder's name
    cameras: list[str] | None = None   # camera folders to convert; None: every camera_*
    split: str = "test"
    overwrite: bool = False
    intrinsics: str | None = None      # path, may hold {camera}; relative to the sequence
    poses: str | None = None           # TUM file; relative to the sequence or absolute
    require_pose: bool = True
    max_skew_ms: dict[str, float] = field(default_factory=lambda: {"depth": 20.0,
                                                                   "pose": 50.0})
    depth_scale: float = 0.001         # metres per depth PNG unit (RealSense: 1 mm)
    resize_to: Any = None              # None | rgb | depth | [H, W]
    T_base_camera: Any = None
    every_n: int = 1
    max_frames: int | None = None      # per camera
    rgb_ext: str = ".png"
    on_error: str = "raise"            # raise | skip (unreadable images dropped, counted)


# --------------------------------------------------------------------------- reading


def stamp_from_name(name: str) -> int | None:
    """``<sec>.<frac>`` (a decimal number of seconds) -> nanoseconds; None if not a stamp."""
    if not _STAMP.match(name):
        return None
    return int(Decimal(name) * 1_000_000_000)


def list_images(folder: Path, exts: tuple[str, ...], report: ConvertReport,
                stream: str) -> tuple[np.ndarray, list[Path]]:
    """Stamped image files of a folder, sorted by stamp; other files counted, not used."""
    if not folder.is_dir():
        raise FrameStoreError(f"{folder}: missing (expected <camera>/{{color,depth}}/images/)")
    items: list[tuple[int, Path]] = []
    counts = report.stream(stream)
    for p in sorted(folder.iterdir()):
        if not p.is_file():
            continue
        stamp = stamp_from_name(p.stem) if p.suffix.lower() in exts else None
        if stamp is None:
            counts["ignored_files"] += 1
            continue
        items.append((stamp, p))
    items.sort(key=lambda sp: sp[0])
    counts["read"] += len(items)
    return np.asarray([s for s, _ in items], np.int64), [p for _, p in items]


def read_intrinsics(path: Path, size_hw: tuple[int, int],
                    notes: list[str] | None = None) -> Camera:
    """Intrinsics of images of size ``size_hw`` (H, W) from a small YAML file.

    Accepted schemas (optionally nested under ``color:`` or ``intrinsics:``):
    ``fx, fy, cx, cy`` or ``K`` / ``k`` / ``camera_matrix`` (9 numbers, 3x3 rows, or
    ``{rows, cols, data}`` as written by ROS camera_calibration / OpenCV), plus optional
    ``width``/``height`` (or ``image_width``/``image_height``): a different size is an error,
    a missing one is taken from ``size_hw`` (noted in ``notes``).
    """
    text = path.read_text()
    text = re.sub(r"^%YAML:?[\d.]*\s*$", "", text, flags=re.M).replace("!!opencv-matrix", "")
    try:
        d = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise FrameStoreError(f"{path}: invalid YAML ({e})") from e
    for key in ("color", "intrinsics"):
        if isinstance(d, dict) and isinstance(d.get(key), dict):
            d = d[key]
    return camera_from_intrinsics(d, str(path), size_hw, error=FrameStoreError, notes=notes)


def read_tum(path: Path) -> tuple[np.ndarray, list[tuple[float, float, float]]]:
    """TUM trajectory ``timestamp tx ty tz qx qy qz qw`` -> stamps (ns) and (x, y, yaw)."""
    if not path.is_file():
        raise FrameStoreError(f"{path}: poses file is missing")
    stamps: list[int] = []
    poses: list[tuple[float, float, float]] = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            if len(parts) != 8:
                raise InputError(f"{len(parts)} fields")
            stamp = int(Decimal(parts[0]) * 1_000_000_000)
            tx, ty, _tz, qx, qy, qz, qw = (float(v) for v in parts[1:])
        except (ValueError, InvalidOperation) as e:
            raise FrameStoreError(f"{path}:{lineno}: expected 'timestamp tx ty tz qx qy qz qw' "
                                  f"(8 numbers), got {line!r} ({e})") from None
        stamps.append(stamp)
        poses.append((tx, ty, yaw_from_quaternion(qx, qy, qz, qw)))
    if not stamps:
        raise FrameStoreError(f"{path}: no poses (only comments or blank lines)")
    order = np.argsort(np.asarray(stamps, np.int64), kind="stable")
    return np.asarray(stamps, np.int64)[order], [poses[i] for i in order]


def _read_color(path: Path) -> np.ndarray:
    img = read_image(path, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise FrameStoreError(f"{path}: expected an 8-bit colour image, got {img.dtype} "
                              f"shape {img.shape}")
    return np.ascontiguousarray(cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB))


def _read_depth(path: Path, scale: float) -> np.ndarray:
    img = read_image(path, cv2.IMREAD_UNCHANGED)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise FrameStoreError(f"{path}: expected a single-channel uint16 depth PNG, got "
                              f"{img.dtype} shape {img.shape}")
    return clean_depth(img.astype(np.float32) * np.float32(scale))


def _find_intrinsics(seq_dir: Path, cam: str, pattern: str | None) -> Path:
    if pattern is not None:
        p = Path(pattern.format(camera=cam))
        p = p if p.is_absolute() else seq_dir / p
        if not p.is_file():
            raise FrameStoreError(f"{p}: intrinsics file for {cam} is missing "
                                  f"(intrinsics={pattern})")
        return p
    tried = [seq_dir / cam / n for n in _INTRINSICS_NAMES]
    for p in tried:
        if p.is_file():
            return p
    loose = sorted(q for d in (seq_dir / cam, seq_dir / cam / "color") if d.is_dir()
                   for q in d.iterdir() if q.suffix in (".yaml", ".yml"))
    if len(loose) == 1:
        return loose[0]
    names = [str(p.relative_to(seq_dir / cam)) for p in tried]
    several = f"; several candidates {[q.name for q in loose]}" if loose else ""
    raise FrameStoreError(f"{seq_dir / cam}: no intrinsics yaml found (tried {names}{several}); "
                          f"set intrinsics=<path, may contain {{camera}}>")


# --------------------------------------------------------------------------- converting


def convert_lilocbench(seq_dir: str | Path, out: str | Path,
                       options: LilocOptions | None = None) -> ConvertReport:
    """Convert one LILocBench sequence folder; every selected camera becomes a sequence."""
    opt = options or LilocOptions()
    seq_dir, out = Path(seq_dir), Path(out)
    _check_options(opt)
    if not seq_dir.is_dir():
        raise FrameStoreError(f"{seq_dir}: sequence folder not found")
    found = sorted(p.name for p in seq_dir.iterdir()
                   if p.is_dir() and p.name.startswith("camera") and (p / "color").is_dir())
    cams = list(opt.cameras) if opt.cameras else found
    if not cams:
        raise FrameStoreError(f"{seq_dir}: no camera_*/color folders (expected the LILocBench "
                              f"layout camera_*/{{color,depth}}/images/<sec>.<nsec>.png)")
    unknown = sorted(set(cams) - set(found))
    if unknown:
        raise ConfigError(f"convert_lilocbench: cameras {unknown} not in {seq_dir} "
                          f"(found {found})")
    report = ConvertReport("lilocbench", str(seq_dir), str(out))

    listing = {}
    for cam in cams:
        color = list_images(seq_dir / cam / "color" / "images", _COLOR_EXT, report,
                            f"{cam}/color")
        depth = list_images(seq_dir / cam / "depth" / "images", (".png",), report,
                            f"{cam}/depth")
        if not color[1]:
            raise FrameStoreError(f"{seq_dir / cam / 'color' / 'images'}: no stamped images")
        listing[cam] = (color, depth)

    first = listing[cams[0]]
    rgb_hw = _read_color(first[0][1][0]).shape[:2]
    if not first[1][1]:
        raise FrameStoreError(f"{seq_dir / cams[0] / 'depth' / 'images'}: no stamped images")
    depth_hw = _read_depth(first[1][1][0], opt.depth_scale).shape
    hw = target_size(opt.resize_to, rgb_hw, depth_hw, f"{seq_dir / cams[0]}")
    camera = _camera(seq_dir, cams, opt.intrinsics, rgb_hw, report)
    if tuple(hw) != tuple(rgb_hw):
        report.notes.append(f"frames resized from {rgb_hw[1]}x{rgb_hw[0]} to {hw[1]}x{hw[0]} "
                            f"(resize_to={opt.resize_to}); intrinsics scaled")
        camera = scale_camera(camera, hw)

    poses = None
    if opt.poses is not None:
        p = Path(opt.poses)
        poses = read_tum(seq_dir / p if (seq_dir / p).is_file() else p)
    else:
        report.notes.append("no poses file configured: frames.csv has empty pose columns")
    T = as_matrix(opt.T_base_camera, "convert_lilocbench.T_base_camera")
    if opt.T_base_camera is None:
        report.notes.append("T_base_camera not configured: identity written")
    meta = StoreMeta(
        name=opt.name or seq_dir.name, camera=camera, T_base_camera=T,
        modalities=("rgb", "tof", "conf"), rgb_ext=opt.rgb_ext, splits={opt.split: list(cams)},
        sequences=list(cams), source=f"LILocBench: {seq_dir}",
        extra={"lilocbench": {"sequence": seq_dir.name, "poses": opt.poses,
                              "max_skew_ms": dict(opt.max_skew_ms),
                              "depth_scale": opt.depth_scale,
                              "confidence": "none: conf = 1 where depth is valid, else 0"}},
    )
    with FrameStoreWriter(out, meta, overwrite=opt.overwrite) as writer:
        for cam in cams:
            frames = _select(cam, *listing[cam], poses, opt, report)
            report.sequences[cam] = _write(cam, frames, hw, opt, writer, report)
    report.write_json(out / REPORT_FILE)
    return report


def _check_options(opt: LilocOptions) -> None:
    for key in ("depth", "pose"):
        skew_ns(opt.max_skew_ms, key, "convert_lilocbench")
    check_common_options("convert_lilocbench", opt.on_error, opt.every_n, opt.max_frames,
                         opt.depth_scale)


def _camera(seq_dir: Path, cams: list[str], pattern: str | None, rgb_hw: tuple[int, int],
            report: ConvertReport) -> Camera:
    """One set of intrinsics for all selected cameras (a frame store holds one camera)."""
    result: Camera | None = None
    first_path = None
    for cam in cams:
        path = _find_intrinsics(seq_dir, cam, pattern)
        sized = read_intrinsics(path, rgb_hw, report.notes)
        if result is None:
            result, first_path = sized, path
        elif not np.allclose(sized.K, result.K, atol=1e-6):
            raise FrameStoreError(
                f"{path}: intrinsics differ from {first_path}; a frame store holds one camera, "
                f"so convert one camera per store (cameras=[{cam}])")
    assert result is not None
    return result


def _select(cam: str, color: tuple[np.ndarray, list[Path]], depth: tuple[np.ndarray, list[Path]],
            poses, opt: LilocOptions, report: ConvertReport) -> list[dict[str, Any]]:
    ref, color_paths = color
    dm = match_nearest(ref, depth[0], skew_ns(opt.max_skew_ms, "depth", "lilocbench"),
                       f"{cam}/depth")
    report.stream(f"{cam}/depth").update(dm.fates)
    pm = None
    if poses is not None:
        pm = match_nearest(ref, poses[0], skew_ns(opt.max_skew_ms, "pose", "lilocbench"),
                           f"poses:{cam}")
        report.stream(f"poses:{cam}").update(pm.fates)
        report.stream(f"poses:{cam}")["read"] = len(poses[0])
    kept = []
    for i in range(len(ref)):
        if not dm.ok[i]:
            report.dropped[f"no_depth_within_{opt.max_skew_ms['depth']:g}ms"] += 1
            continue
        pose = None
        if pm is not None:
            if pm.ok[i]:
                pose = poses[1][pm.index[i]]
            elif opt.require_pose:
                report.dropped[f"no_pose_within_{opt.max_skew_ms['pose']:g}ms"] += 1
                continue
            else:
                report.counts["written_without_pose"] += 1
        kept.append({"stamp": int(ref[i]), "color": color_paths[i],
                     "depth": depth[1][dm.index[i]], "pose": pose})
    return thin_frames(kept, opt.every_n, opt.max_frames, report)


def _write(cam: str, frames: list[dict[str, Any]], hw: tuple[int, int], opt: LilocOptions,
           writer: FrameStoreWriter, report: ConvertReport) -> int:
    written = 0
    for fr in tqdm(frames, desc=f"lilocbench {cam}", disable=None):
        try:
            rgb = _read_color(fr["color"])
            depth = _read_depth(fr["depth"], opt.depth_scale)
            if opt.resize_to is None and depth.shape != rgb.shape[:2]:
                raise FrameStoreError(f"{fr['depth']}: {depth.shape[1]}x{depth.shape[0]}, but "
                                      f"{fr['color'].name} is {rgb.shape[1]}x{rgb.shape[0]}")
            if opt.resize_to is None and rgb.shape[:2] != tuple(hw):
                raise FrameStoreError(f"{fr['color']}: {rgb.shape[1]}x{rgb.shape[0]}, expected "
                                      f"{hw[1]}x{hw[0]} like the first image")
        except FrameStoreError as e:
            if opt.on_error == "raise":
                raise
            report.dropped["unreadable_image"] += 1
            if len(report.notes) < 50:
                report.notes.append(f"skipped: {e}")
            continue
        rgb, depth = resize_image(rgb, hw), resize_nearest(depth, hw)
        writer.write(cam, written, fr["stamp"], fr["pose"], rgb=rgb, tof=depth,
                     conf=(depth > 0).astype(np.float32))
        written += 1
    report.stream(f"{cam}/color")["written"] = written
    return written


# --------------------------------------------------------------------------- CLI


def run(cfg: DictConfig) -> int:
    """``distill data convert-lilocbench root=<sequence folder> out=... [poses=...]``."""
    check_required(cfg, ("root", "out"), "convert_lilocbench")
    opts = to_dataclass(LilocOptions, options_dict(cfg, ("root", "out")), "convert_lilocbench")
    report = convert_lilocbench(cfg.root, cfg.out, opts)
    print(report.table())
    print(f"report: {Path(cfg.out) / REPORT_FILE}")
    return 0
