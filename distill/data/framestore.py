"""The frame store: one folder format for synthetic, converted and labelled data.

Layout (see DESIGN.md)::

    dataset.yaml              metadata (validated by :class:`StoreMeta`)
    <seq>/frames.csv          index, stamp_ns, x, y, yaw (pose columns empty when unknown)
    <seq>/rgb/NNNNNN.png|jpg  8-bit colour
    <seq>/tof/NNNNNN.png      uint16 millimetres, 0 = invalid, registered to rgb
    <seq>/conf/NNNNNN.png     uint8 confidence * 255
    <seq>/gt/NNNNNN.png       uint16 millimetres true depth, 0 = no truth
    <seq>/teacher/NNNNNN.npy  float16 raw teacher output (kind in dataset.yaml)
    <seq>/seg/NNNNNN.png      uint8 class id, 255 = ignore
    <seq>/scan/NNNNNN.npy     float32 LiDAR ranges (REP-117: +inf no return, nan error)
    <seq>/normal/NNNNNN.png   optional: uint8 RGB = (n + 1) * 127.5, true surface normal in
                              the camera optical frame (0, 0, 0 where nothing is hit)
    <seq>/material/NNNNNN.png optional: uint8 material id (names in extra.materials), 255 none
    <seq>/map.yaml, map.pgm   true occupancy in the height band (map_server format)
    <seq>/dynamic.csv         moving objects per frame (synthetic world only)

Inside the code depth is float32 metres with 0 meaning invalid; millimetres exist only on disk.
Every read error names the file and what was expected. With ``on_error="skip"`` a bad frame
is skipped and counted in :attr:`FrameStore.report` instead of raising.
"""

from __future__ import annotations

import csv
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.core.errors import InputError
from distill.data.depth import depth_to_mm, mm_to_depth

FORMAT_VERSION = 1
MODALITIES = ("rgb", "tof", "conf", "gt", "teacher", "seg", "scan", "normal", "material")
TEACHER_KINDS = ("metric_depth", "relative_depth", "relative_disparity")
_EXT = {"tof": ".png", "conf": ".png", "gt": ".png", "seg": ".png", "teacher": ".npy",
        "normal": ".png", "material": ".png",
        "scan": ".npy"}
_SLICE = re.compile(r"^(?P<seq>[^\[\]]+)(\[(?P<start>-?\d*):(?P<stop>-?\d*)\])?$")


class FrameStoreError(InputError):
    """A frame store file is missing, malformed or inconsistent; the message names it."""


# --------------------------------------------------------------------------- metadata


@dataclass
class Camera:
    """Pinhole camera: image size and intrinsics (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], np.float64)

    @property
    def size(self) -> tuple[int, int]:
        """(H, W)."""
        return (self.height, self.width)

    def to_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height,
                "K": [float(v) for v in self.K.reshape(-1)]}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> Camera:
        try:
            K = np.asarray(d["K"], dtype=np.float64).reshape(3, 3)
            return cls(int(d["width"]), int(d["height"]), K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        except (KeyError, TypeError, ValueError) as e:
            raise FrameStoreError(
                f"{where}: expected width, height and K (9 numbers, row-major), got {d!r}"
            ) from e


@dataclass
class Lidar:
    """A planar LiDAR: mounting, beam angles (radians) and range limits (metres)."""

    T_base_lidar: np.ndarray
    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float

    @property
    def num_beams(self) -> int:
        return int(round((self.angle_max - self.angle_min) / self.angle_increment)) + 1

    @property
    def angles(self) -> np.ndarray:
        return (self.angle_min + self.angle_increment * np.arange(self.num_beams)).astype(
            np.float32)

    @property
    def height(self) -> float:
        """Mounting height above the base frame (the z of ``T_base_lidar``)."""
        return float(self.T_base_lidar[2, 3])

    def to_dict(self) -> dict[str, Any]:
        return {"T_base_lidar": _mat_list(self.T_base_lidar), "angle_min": self.angle_min,
                "angle_max": self.angle_max, "angle_increment": self.angle_increment,
                "range_min": self.range_min, "range_max": self.range_max}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> Lidar:
        try:
            return cls(_mat(d["T_base_lidar"], f"{where}.T_base_lidar"), float(d["angle_min"]),
                       float(d["angle_max"]), float(d["angle_increment"]),
                       float(d["range_min"]), float(d["range_max"]))
        except (KeyError, TypeError, ValueError) as e:
            raise FrameStoreError(
                f"{where}: expected T_base_lidar (4x4) and numbers angle_min, angle_max, "
                f"angle_increment, range_min, range_max; {e}") from e


@dataclass
class StoreMeta:
    """Contents of ``dataset.yaml``."""

    name: str
    camera: Camera
    T_base_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    lidar: Lidar | None = None
    modalities: tuple[str, ...] = ("rgb",)
    rgb_ext: str = ".png"
    teacher_kind: str | None = None
    teacher_name: str | None = None
    classes: tuple[str, ...] = CLASSES
    splits: dict[str, list[str]] = field(default_factory=dict)
    sequences: list[str] = field(default_factory=list)
    fps: float | None = None
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "source": self.source,
            "depth_units": "mm",
            "cameras": {"rgb": self.camera.to_dict(), "tof": "registered_to_rgb"},
            "T_base_camera": _mat_list(self.T_base_camera),
            "lidar": self.lidar.to_dict() if self.lidar else None,
            "modalities": list(self.modalities),
            "rgb_ext": self.rgb_ext,
            "teacher": ({"kind": self.teacher_kind, "name": self.teacher_name}
                        if self.teacher_kind else None),
            "classes": list(self.classes),
            "fps": self.fps,
            "sequences": list(self.sequences),
            "splits": {k: list(v) for k, v in self.splits.items()},
            "extra": self.extra,
        }

    @classmethod
    def from_dict(cls, d: Any, where: str) -> StoreMeta:
        if not isinstance(d, dict):
            raise FrameStoreError(f"{where}: expected a mapping, got {type(d).__name__}")
        for key in ("name", "cameras", "modalities", "sequences"):
            if key not in d:
                raise FrameStoreError(f"{where}: missing required field '{key}'")
        version = d.get("format_version", FORMAT_VERSION)
        if version != FORMAT_VERSION:
            raise FrameStoreError(f"{where}: format_version {version} is not supported "
                                  f"(expected {FORMAT_VERSION})")
        cams = d["cameras"]
        if not isinstance(cams, dict) or "rgb" not in cams:
            raise FrameStoreError(f"{where}: field 'cameras' needs an 'rgb' entry")
        mods = tuple(d["modalities"])
        unknown = set(mods) - set(MODALITIES)
        if unknown or "rgb" not in mods:
            raise FrameStoreError(f"{where}: field 'modalities' must include rgb and only "
                                  f"{list(MODALITIES)}; got {list(mods)}")
        teacher = d.get("teacher") or None
        kind = name = None
        if teacher is not None and not isinstance(teacher, dict):
            raise FrameStoreError(f"{where}: field 'teacher' must be a mapping with kind and "
                                  f"name (or null), got {teacher!r}")
        if teacher is not None:
            kind, name = teacher.get("kind"), teacher.get("name")
            if kind not in TEACHER_KINDS:
                raise FrameStoreError(f"{where}: teacher.kind must be one of "
                                      f"{list(TEACHER_KINDS)}, got {kind!r}")
        if "teacher" in mods and kind is None:
            raise FrameStoreError(f"{where}: modality 'teacher' listed but no teacher.kind")
        classes = tuple(d.get("classes", CLASSES))
        if classes != CLASSES:
            raise FrameStoreError(f"{where}: field 'classes' must be {list(CLASSES)} in this "
                                  f"order, got {list(classes)}")
        rgb_ext = d.get("rgb_ext", ".png")
        if rgb_ext not in (".png", ".jpg"):
            raise FrameStoreError(f"{where}: rgb_ext must be .png or .jpg, got {rgb_ext!r}")
        lidar = d.get("lidar")
        return cls(
            name=str(d["name"]),
            camera=Camera.from_dict(cams["rgb"], f"{where}: cameras.rgb"),
            T_base_camera=_mat(d.get("T_base_camera", np.eye(4).tolist()),
                               f"{where}: T_base_camera"),
            lidar=Lidar.from_dict(lidar, f"{where}: lidar") if lidar else None,
            modalities=mods, rgb_ext=rgb_ext, teacher_kind=kind, teacher_name=name,
            classes=classes,
            splits={str(k): [str(s) for s in v] for k, v in (d.get("splits") or {}).items()},
            sequences=[str(s) for s in d["sequences"]],
            fps=d.get("fps"), source=str(d.get("source", "")), extra=d.get("extra") or {},
        )


def _mat(value: Any, where: str) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError) as e:
        raise FrameStoreError(f"{where}: expected a 4x4 matrix (16 numbers)") from e
    return m


def _mat_list(m: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(m).reshape(4, 4)]


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class FrameRef:
    """One frame of one sequence."""

    seq: str
    index: int

    def __str__(self) -> str:
        return f"{self.seq}/{self.index:06d}"


@dataclass
class Frame:
    """A frame in SI units. Missing modalities are None.

    rgb: (H, W, 3) uint8 RGB. tof, gt: (H, W) float32 metres, 0 = invalid. conf: (H, W)
    float32 in [0, 1]. teacher: (H, W) float32 raw teacher output. seg: (H, W) uint8.
    scan: (N,) float32 ranges. pose: (x, y, yaw) in the map frame or None.
    normal: (H, W, 3) float32 unit normals in the camera optical frame (0 where none).
    material: (H, W) uint8 material ids (255 = none).
    """

    ref: FrameRef
    stamp_ns: int
    pose: tuple[float, float, float] | None = None
    rgb: np.ndarray | None = None
    tof: np.ndarray | None = None
    conf: np.ndarray | None = None
    gt: np.ndarray | None = None
    teacher: np.ndarray | None = None
    seg: np.ndarray | None = None
    scan: np.ndarray | None = None
    normal: np.ndarray | None = None
    material: np.ndarray | None = None


@dataclass
class FrameInfo:
    index: int
    stamp_ns: int
    pose: tuple[float, float, float] | None
    seq: str = ""


# --------------------------------------------------------------------------- reading


def read_image(path: Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """Decode a PNG/JPEG, refusing truncated files (OpenCV would decode them partially)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FrameStoreError(f"{path}: file is missing") from None
    ext = path.suffix.lower()
    if ext == ".png":
        if not data.startswith(b"\x89PNG\r\n\x1a\n"):
            raise FrameStoreError(f"{path}: not a PNG file (bad signature)")
        if b"IEND" not in data[-16:]:
            raise FrameStoreError(f"{path}: truncated PNG (no IEND chunk at the end)")
    elif ext in (".jpg", ".jpeg"):
        if not data.startswith(b"\xff\xd8"):
            raise FrameStoreError(f"{path}: not a JPEG file (bad signature)")
        if not data.rstrip(b"\x00").endswith(b"\xff\xd9"):
            raise FrameStoreError(f"{path}: truncated JPEG (no end-of-image marker)")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise FrameStoreError(f"{path}: corrupt image (could not be decoded)")
    return img


def _check(arr: np.ndarray, path: Path, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    if arr.dtype != np.dtype(dtype):
        raise FrameStoreError(f"{path}: dtype {arr.dtype}, expected {np.dtype(dtype)}")
    if tuple(arr.shape) != tuple(shape):
        raise FrameStoreError(f"{path}: shape {tuple(arr.shape)}, expected {tuple(shape)}")
    return arr


def _read_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FrameStoreError(f"{path}: file is missing") from None
    except (ValueError, OSError, EOFError) as e:
        raise FrameStoreError(f"{path}: corrupt or truncated .npy ({e})") from e


class FrameStore:
    """Reads a frame store, validating ``dataset.yaml`` on open and every file on read."""

    def __init__(self, root: str | os.PathLike, on_error: str = "raise"):
        if on_error not in ("raise", "skip"):
            raise InputError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        self.root = Path(root)
        self.on_error = on_error
        meta_path = self.root / "dataset.yaml"
        if not meta_path.is_file():
            raise FrameStoreError(f"{meta_path}: missing; {self.root} is not a frame store")
        try:
            raw = yaml.safe_load(meta_path.read_text())
        except yaml.YAMLError as e:
            raise FrameStoreError(f"{meta_path}: invalid YAML ({e})") from e
        self.meta = StoreMeta.from_dict(raw, str(meta_path))
        self._frames: dict[str, list[FrameInfo]] = {}
        self._info: dict[str, dict[int, FrameInfo]] = {}
        for seq in self.meta.sequences:
            self._frames[seq] = self._read_index(seq)
            self._info[seq] = {fi.index: fi for fi in self._frames[seq]}
        for split, entries in self.meta.splits.items():
            for entry in entries:
                self._parse_slice(entry, f"{meta_path}: splits.{split}")
        self.report: Counter[str] = Counter()
        self.skipped: list[tuple[str, str]] = []

    # ---- index
    def _read_index(self, seq: str) -> list[FrameInfo]:
        path = self.root / seq / "frames.csv"
        if not path.is_file():
            raise FrameStoreError(f"{path}: missing (sequence '{seq}' is listed in dataset.yaml)")
        rows: list[FrameInfo] = []
        seen: set[int] = set()
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            need = {"index", "stamp_ns", "x", "y", "yaw"}
            if reader.fieldnames is None or not need <= set(reader.fieldnames):
                raise FrameStoreError(f"{path}: header must hold {sorted(need)}, "
                                      f"got {reader.fieldnames}")
            for lineno, row in enumerate(reader, start=2):
                try:
                    pose = None
                    if row["x"] not in ("", None):
                        pose = (float(row["x"]), float(row["y"]), float(row["yaw"]))
                    info = FrameInfo(int(row["index"]), int(row["stamp_ns"]), pose, seq)
                except (TypeError, ValueError) as e:
                    raise FrameStoreError(f"{path}:{lineno}: bad row {row} ({e})") from e
                if info.index in seen:
                    raise FrameStoreError(f"{path}:{lineno}: duplicate frame index {info.index}")
                seen.add(info.index)
                rows.append(info)
        return rows

    def _parse_slice(self, entry: str, where: str) -> tuple[str, slice]:
        m = _SLICE.match(entry.strip())
        if not m or m["seq"] not in self._frames:
            raise FrameStoreError(f"{where}: entry {entry!r} must be a listed sequence, "
                                  f"optionally sliced as seq[start:stop]")
        start = int(m["start"]) if m["start"] else None
        stop = int(m["stop"]) if m["stop"] else None
        return m["seq"], slice(start, stop)

    @property
    def sequences(self) -> list[str]:
        return list(self.meta.sequences)

    @property
    def camera(self) -> Camera:
        return self.meta.camera

    def has(self, modality: str) -> bool:
        return modality in self.meta.modalities

    def frame_infos(self, seq: str) -> list[FrameInfo]:
        return self._frames[seq]

    def frames(self, split: str | None = None) -> list[FrameRef]:
        """All frames, or those of a split (an unknown split's error lists those that exist)."""
        if split is None:
            return [FrameRef(s, fi.index) for s in self.meta.sequences for fi in self._frames[s]]
        if split not in self.meta.splits:
            raise FrameStoreError(f"{self.root / 'dataset.yaml'}: no split '{split}'; "
                                  f"splits are {sorted(self.meta.splits)}")
        out: list[FrameRef] = []
        for entry in self.meta.splits[split]:
            seq, sl = self._parse_slice(entry, f"splits.{split}")
            out += [FrameRef(seq, fi.index) for fi in self._frames[seq][sl]]
        return out

    def __len__(self) -> int:
        return sum(len(v) for v in self._frames.values())

    def path(self, ref: FrameRef, modality: str) -> Path:
        return frame_path(self.root, self.meta, ref, modality)

    # ---- frames
    def read(self, ref: FrameRef, modalities: tuple[str, ...] | None = None) -> Frame | None:
        """Read a frame. Returns None only when ``on_error='skip'`` and the frame is bad."""
        try:
            return self._read(ref, modalities)
        except FrameStoreError as e:
            if self.on_error == "raise":
                raise
            self.report["skipped"] += 1
            self.report[f"skipped:{skip_reason(str(e))}"] += 1
            self.skipped.append((str(ref), str(e)))
            return None

    def _read(self, ref: FrameRef, modalities: tuple[str, ...] | None) -> Frame:
        info = self._info.get(ref.seq, {}).get(ref.index)
        if info is None:
            raise FrameStoreError(f"{self.root / ref.seq / 'frames.csv'}: no frame {ref.index}")
        mods = self.meta.modalities if modalities is None else modalities
        for m in mods:
            if m not in self.meta.modalities:
                raise FrameStoreError(f"{self.root / 'dataset.yaml'}: modality '{m}' requested "
                                      f"but the store has only {list(self.meta.modalities)}")
        hw = self.meta.camera.size
        fr = Frame(ref=ref, stamp_ns=info.stamp_ns, pose=info.pose)
        for m in mods:
            p = self.path(ref, m)
            if m == "rgb":
                img = read_image(p, cv2.IMREAD_UNCHANGED)
                if img.ndim == 2 or img.shape[2] not in (3, 4):
                    raise FrameStoreError(f"{p}: expected a colour image, got shape {img.shape}")
                _check(img[..., :3], p, (*hw, 3), np.uint8)
                fr.rgb = np.ascontiguousarray(cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB))
            elif m in ("tof", "gt"):
                setattr(fr, m, mm_to_depth(_check(read_image(p), p, hw, np.uint16)))
            elif m == "conf":
                fr.conf = _check(read_image(p), p, hw, np.uint8).astype(np.float32) / 255.0
            elif m == "seg":
                seg = _check(read_image(p), p, hw, np.uint8)
                bad = (seg >= len(CLASSES)) & (seg != IGNORE_INDEX)
                if bad.any():
                    raise FrameStoreError(f"{p}: class ids {sorted(set(seg[bad].tolist()))} "
                                          f"are outside 0..{len(CLASSES) - 1} and 255")
                fr.seg = seg
            elif m == "teacher":
                t = _read_npy(p)
                if t.dtype not in (np.float16, np.float32):
                    raise FrameStoreError(f"{p}: dtype {t.dtype}, expected float16")
                fr.teacher = _check(t.astype(np.float32), p, hw, np.float32)
            elif m == "scan":
                s = _read_npy(p)
                n = self.meta.lidar.num_beams if self.meta.lidar else s.shape[0]
                fr.scan = _check(s, p, (n,), np.float32)
            elif m == "normal":
                img = _check(read_image(p), p, (*hw, 3), np.uint8)
                n = cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(np.float32) / 127.5 - 1.0
                norm = np.linalg.norm(n, axis=-1, keepdims=True)
                fr.normal = np.where(norm > 0.5, n / np.maximum(norm, 1e-6), 0).astype(np.float32)
            elif m == "material":
                fr.material = _check(read_image(p), p, hw, np.uint8)
        return fr

    def read_map(self, seq: str):
        """The sequence's true occupancy map (:class:`OccupancyMap`)."""
        from distill.data.occupancy_map import OccupancyMap

        return OccupancyMap.load(self.root / seq / "map.yaml")

    def validate(self, split: str | None = None) -> Counter[str]:
        """Read every frame; returns counts (raises on the first bad one unless skipping)."""
        counts: Counter[str] = Counter()
        for ref in self.frames(split):
            counts["ok" if self.read(ref) is not None else "bad"] += 1
        return counts


def skip_reason(msg: str) -> str:
    """A short, stable key for a read error (``"truncated PNG"``, ``"dtype uint8"``) used
    when counting skipped frames; the full message is kept beside it."""
    tail = msg.split(": ", 1)[-1]
    return tail.split(" (")[0].split(",")[0][:60]


def frame_path(root: Path, meta: StoreMeta, ref: FrameRef, modality: str) -> Path:
    """``<root>/<seq>/<modality>/NNNNNN.<ext>``."""
    ext = meta.rgb_ext if modality == "rgb" else _EXT[modality]
    return Path(root) / ref.seq / modality / f"{ref.index:06d}{ext}"


# --------------------------------------------------------------------------- writing


class FrameStoreWriter:
    """Writes a frame store; ``close()`` writes each ``frames.csv`` and ``dataset.yaml``.

    Use as a context manager. Arrays are validated against the camera size and written in
    the on-disk encodings above (metres -> uint16 mm, confidence -> uint8).
    """

    def __init__(self, root: str | os.PathLike, meta: StoreMeta, overwrite: bool = False,
                 jpeg_quality: int = 95):
        self.root = Path(root)
        if (self.root / "dataset.yaml").exists() and not overwrite:
            raise FrameStoreError(f"{self.root}: a frame store exists already "
                                  f"(pass overwrite=true to replace it)")
        self.root.mkdir(parents=True, exist_ok=True)
        self.meta = meta
        self.jpeg_quality = jpeg_quality
        self._rows: dict[str, list[FrameInfo]] = {s: [] for s in meta.sequences}
        for seq in meta.sequences:
            self._mkdirs(seq)

    def _mkdirs(self, seq: str) -> None:
        for m in self.meta.modalities:
            (self.root / seq / m).mkdir(parents=True, exist_ok=True)

    def add_sequence(self, seq: str) -> None:
        if seq not in self._rows:
            self._rows[seq] = []
            self.meta.sequences.append(seq)
            self._mkdirs(seq)

    def write(self, seq: str, index: int, stamp_ns: int,
              pose: tuple[float, float, float] | None = None, **arrays: np.ndarray | None) -> None:
        """Write one frame; keyword arrays are the modalities (SI units, see :class:`Frame`)."""
        if seq not in self._rows:
            self.add_sequence(seq)
        self.record(self.write_files(seq, index, stamp_ns, pose, **arrays))

    def record(self, info: FrameInfo, seq: str | None = None) -> None:
        """Add a frame written by :meth:`write_files` (e.g. in a worker process) to the index."""
        self._rows[seq or info.seq].append(info)

    def write_files(self, seq: str, index: int, stamp_ns: int,
                    pose: tuple[float, float, float] | None = None,
                    **arrays: np.ndarray | None) -> FrameInfo:
        """Encode and write one frame's files without indexing it; returns its index row."""
        missing = [m for m in self.meta.modalities if arrays.get(m) is None]
        if missing:
            raise FrameStoreError(f"{seq}/{index:06d}: modalities {missing} are declared in "
                                  f"dataset.yaml but were not given")
        extra = [m for m, a in arrays.items() if a is not None and m not in self.meta.modalities]
        if extra:
            raise FrameStoreError(f"{seq}/{index:06d}: modalities {extra} are not declared")
        hw = self.meta.camera.size
        ref = FrameRef(seq, index)
        for m in self.meta.modalities:
            a = np.asarray(arrays[m])
            p = frame_path(self.root, self.meta, ref, m)
            want = (*hw, 3) if m in ("rgb", "normal") else hw
            if m != "scan" and a.shape != want:
                raise FrameStoreError(f"{ref}: {m} has shape {a.shape}, expected {want}")
            if m == "rgb" and a.dtype != np.uint8:
                raise FrameStoreError(f"{ref}: rgb has dtype {a.dtype}, expected uint8 (0..255)")
            if m == "seg":
                if not np.issubdtype(a.dtype, np.integer):
                    raise FrameStoreError(f"{ref}: seg has dtype {a.dtype}, expected integers")
                bad = (a >= len(CLASSES)) & (a != IGNORE_INDEX) | (a < 0)
                if bad.any():
                    raise FrameStoreError(f"{ref}: seg holds ids {sorted(set(a[bad].tolist()))[:5]}"
                                          f" outside 0..{len(CLASSES) - 1} and {IGNORE_INDEX}")
            if m == "rgb":
                enc = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
                params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality] if p.suffix == ".jpg" \
                    else [cv2.IMWRITE_PNG_COMPRESSION, 1]
                _imwrite(p, enc, params)
            elif m in ("tof", "gt"):
                _imwrite(p, depth_to_mm(a), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            elif m == "conf":
                c = np.clip(np.nan_to_num(a.astype(np.float32)), 0, 1)
                _imwrite(p, np.rint(c * 255).astype(np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            elif m == "seg":
                _imwrite(p, a.astype(np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            elif m == "teacher":
                np.save(p, a.astype(np.float16))
            elif m == "scan":
                np.save(p, a.astype(np.float32).reshape(-1))
            elif m == "normal":
                enc = np.rint((np.clip(np.nan_to_num(a), -1, 1) + 1) * 127.5).astype(np.uint8)
                enc[~np.isfinite(a).all(-1) | ~(np.abs(a).sum(-1) > 0)] = 128  # "no surface"
                _imwrite(p, cv2.cvtColor(enc, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            elif m == "material":
                _imwrite(p, a.astype(np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        return FrameInfo(index, int(stamp_ns), pose, seq)

    def write_map(self, seq: str, occ_map) -> None:
        occ_map.save(self.root / seq / "map.yaml")

    def close(self) -> StoreMeta:
        for seq, rows in self._rows.items():
            rows.sort(key=lambda r: r.index)
            path = self.root / seq / "frames.csv"
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["index", "stamp_ns", "x", "y", "yaw"])
                for r in rows:
                    pose = ["", "", ""] if r.pose is None else [f"{v:.6f}" for v in r.pose]
                    w.writerow([r.index, r.stamp_ns, *pose])
        write_meta(self.root, self.meta)
        return self.meta

    def __enter__(self) -> FrameStoreWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()


def write_meta(root: str | os.PathLike, meta: StoreMeta) -> None:
    """Write ``dataset.yaml`` atomically (used by the writer and by ``distill label``)."""
    path = Path(root) / "dataset.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(meta.to_dict(), sort_keys=False))
    os.replace(tmp, path)


def _imwrite(path: Path, img: np.ndarray, params: list[int]) -> None:
    ok, buf = cv2.imencode(path.suffix, img, params)
    if not ok:
        raise FrameStoreError(f"{path}: could not encode image")
    path.write_bytes(buf.tobytes())
