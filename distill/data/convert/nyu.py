"""NYU Depth V2 labelled set (``nyu_depth_v2_labeled.mat``) -> frame store.

The .mat file is MATLAB v7.3, i.e. HDF5; h5py shows MATLAB's column-major arrays transposed:
``images`` (N, 3, W, H) uint8, ``depths`` / ``rawDepths`` (N, W, H) float32 metres,
``labels`` (N, W, H) uint16 (0 = unlabelled, k = the k-th entry of ``names``), ``names``
(1, 894) object references to uint16 character arrays. Every frame is transposed back to
(H, W). The split file gives 1-based indices (``splits.mat``: ``trainNdxs`` 795,
``testNdxs`` 654); each split becomes a sequence.

Written modalities: rgb; gt = ``depths`` (the labelled set's inpainted depth is ground truth);
seg = the six classes via :mod:`distill.data.convert.nyu_classes` (unlabelled -> 255). With
the default ``tof_source=depths`` there is no tof/conf: the hybrid target then comes from gt
with its own range limit (``hybrid.gt_d_max``, 10 m), i.e. direct supervision as in the
paper. (Writing the same depth as tof would put it under the ToF range limit of 5 m and
leave NYU's 5-10 m pixels without a target.) ``tof_source=rawDepths`` adds tof = the raw
Kinect depth (with its holes) and conf = 1 where it is valid, else 0, for ToF-like runs.
"""

from __future__ import annotations

import csv
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from omegaconf import DictConfig
from tqdm import tqdm

from distill.config import ConfigError, to_dataclass
from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.data.convert import (
    REPORT_FILE,
    ConvertReport,
    camera_from_intrinsics,
    check_required,
    options_dict,
)
from distill.data.convert.nyu_classes import label_lut
from distill.data.depth import clean_depth
from distill.data.framestore import Camera, FrameStoreError, FrameStoreWriter, StoreMeta
from distill.data.resize import scale_camera

#: The standard NYU Kinect colour intrinsics at 640 x 480.
NYU_CAMERA = {"width": 640, "height": 480, "fx": 518.857901, "fy": 519.469611,
              "cx": 325.582449, "cy": 253.736166}
_SPLIT_NAMES = {"trainNdxs": "train", "testNdxs": "test"}


@dataclass
class NyuOptions:
    """Options of :func:`convert_nyu` (the keys of ``conf/convert_nyu.yaml`` besides paths)."""

    name: str = "nyu_depth_v2"
    overwrite: bool = False
    sequences: dict[str, str] | None = None  # out name -> split key; None: every split
    val_limit: int | None = None              # adds split 'val' = val_from[0:val_limit]
    val_from: str = "test"
    limit: int | None = None                  # at most this many frames per sequence
    tof_source: str = "depths"                # depths | rawDepths
    camera: dict[str, float] = field(default_factory=lambda: dict(NYU_CAMERA))
    class_overrides: dict[str, str] = field(default_factory=dict)
    rgb_ext: str = ".png"


# --------------------------------------------------------------------------- reading


def _open_mat(path: Path):
    import h5py

    if not path.is_file():
        raise FrameStoreError(f"{path}: file is missing (expected nyu_depth_v2_labeled.mat)")
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise FrameStoreError(f"{path}: not an HDF5 file; the NYU labelled set is a MATLAB "
                              f"v7.3 (HDF5) .mat file ({e})") from e


def _dataset(f, key: str, path: Path, ndim: int):
    if key not in f:
        raise FrameStoreError(f"{path}: no dataset '{key}' (found {sorted(f.keys())}); "
                              f"expected the NYU labelled layout")
    ds = f[key]
    if len(ds.shape) != ndim:
        raise FrameStoreError(f"{path}: dataset '{key}' has shape {ds.shape}, expected "
                              f"{ndim} dimensions")
    return ds


def _matlab_string(f, ref, where: str) -> str:
    obj = f[ref]
    if obj.attrs.get("MATLAB_empty", 0):
        return ""
    data = obj[()]
    if data.dtype.kind in ("S", "O"):
        return b"".join(np.asarray(data).ravel().tolist()).decode()
    if data.dtype.kind not in ("u", "i"):
        raise FrameStoreError(f"{where}: expected a MATLAB char array (uint16), "
                              f"got dtype {data.dtype}")
    return "".join(chr(int(c)) for c in np.asarray(data).ravel())


def read_names(f, path: Path) -> list[str]:
    """The label names: ``names`` holds references to MATLAB strings (uint16 chars)."""
    ds = _dataset(f, "names", path, 2)
    refs = np.asarray(ds[()]).ravel()
    return [_matlab_string(f, r, f"{path}: names[{i}]") for i, r in enumerate(refs)]


def read_splits(path: str | Path) -> dict[str, list[int]]:
    """Named lists of 1-based frame indices from splits.mat, a YAML mapping or a text file.

    splits.mat keys trainNdxs / testNdxs are renamed train / test. A text file holds one
    split per line (``name: 1 2 3`` or ``name 1,2,3``), or only numbers (one split named
    after the file). ``#`` starts a comment.
    """
    path = Path(path)
    if not path.is_file():
        raise FrameStoreError(f"{path}: split file is missing")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        raw = _splits_mat(path)
    elif suffix in (".yaml", ".yml", ".json"):
        try:
            raw = yaml.safe_load(path.read_text())
        except yaml.YAMLError as e:
            raise FrameStoreError(f"{path}: invalid YAML ({e})") from e
        if not isinstance(raw, dict):
            raise FrameStoreError(f"{path}: expected a mapping of split name -> index list")
    else:
        raw = _splits_text(path)
    out: dict[str, list[int]] = {}
    for key, values in raw.items():
        arr = np.asarray(values, dtype=np.float64).ravel()
        if arr.size and not np.all(arr == np.rint(arr)):
            raise FrameStoreError(f"{path}: split '{key}' holds non-integer indices")
        out[_SPLIT_NAMES.get(str(key), str(key))] = [int(v) for v in arr]
    if not out:
        raise FrameStoreError(f"{path}: no split found (expected e.g. trainNdxs and testNdxs)")
    return out


def _splits_mat(path: Path) -> dict[str, Any]:
    import scipy.io

    try:
        mat = scipy.io.loadmat(path)
        return {k: v for k, v in mat.items()
                if not k.startswith("__") and isinstance(v, np.ndarray) and v.dtype.kind in "uif"}
    except NotImplementedError:  # MATLAB v7.3: HDF5
        import h5py

        with h5py.File(path, "r") as f:
            return {k: np.asarray(f[k][()]) for k in f.keys()
                    if hasattr(f[k], "dtype") and f[k].dtype.kind in "uif"}
    except ValueError as e:
        raise FrameStoreError(f"{path}: not a MATLAB .mat split file ({e})") from e


def _splits_text(path: Path) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    numbers: list[float] = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = [t for t in re.split(r"[\s,:=]+", line) if t]
        try:
            if re.fullmatch(r"[-+]?\d+(\.0*)?", tokens[0]):
                numbers += [float(t) for t in tokens]
            else:
                out[tokens[0]] = [float(t) for t in tokens[1:]]
        except ValueError:
            raise FrameStoreError(f"{path}:{lineno}: expected 'name: i j k' or numbers, "
                                  f"got {line!r}") from None
    if numbers:
        if out:
            raise FrameStoreError(f"{path}: mixes named lines and bare numbers")
        out[path.stem] = numbers
    return out


def _select(splits: dict[str, list[int]], sequences: dict[str, str] | None, n: int,
            where: str) -> dict[str, list[int]]:
    """The sequences to write: out name -> 1-based indices, checked against the file.

    ``sequences`` values may use the splits.mat names (trainNdxs, testNdxs) or the names
    :func:`read_splits` gives them (train, test).
    """
    if sequences is None:
        chosen = dict(splits)
    else:
        keys = {out: _SPLIT_NAMES.get(str(key), str(key)) for out, key in sequences.items()}
        missing = sorted(str(sequences[out]) for out, key in keys.items() if key not in splits)
        if missing:
            raise ConfigError(f"{where}: sequences refer to splits {missing}, but the split "
                              f"file has {sorted(splits)}")
        chosen = {out: splits[key] for out, key in keys.items()}
    seen: dict[int, str] = {}
    for seq, idx in chosen.items():
        bad = [i for i in idx if not 1 <= i <= n]
        if bad:
            raise FrameStoreError(f"{where}: split '{seq}' has indices {bad[:5]} outside 1..{n} "
                                  f"(indices are 1-based, as in splits.mat)")
        dup = sorted(i for i, c in Counter(idx).items() if c > 1)
        if dup:
            raise FrameStoreError(f"{where}: split '{seq}' repeats indices {dup[:5]}")
        for i in idx:
            if i in seen:
                raise FrameStoreError(f"{where}: index {i} is in both '{seen[i]}' and '{seq}' "
                                      f"(splits must not overlap)")
            seen[i] = seq
    return chosen


# --------------------------------------------------------------------------- converting


def convert_nyu(mat_path: str | Path, split_path: str | Path | None, out: str | Path,
                options: NyuOptions | None = None) -> ConvertReport:
    """Convert the NYU labelled .mat into a frame store at ``out``; see the module doc.

    ``split_path`` None writes every frame into one sequence ``all``.
    """
    opt = options or NyuOptions()
    mat_path, out = Path(mat_path), Path(out)
    if opt.tof_source not in ("depths", "rawDepths"):
        raise ConfigError(f"convert_nyu: tof_source must be depths or rawDepths, "
                          f"got {opt.tof_source!r}")
    report = ConvertReport("nyu", str(mat_path), str(out))
    with _open_mat(mat_path) as f:
        images = _dataset(f, "images", mat_path, 4)
        n, c, w, h = images.shape
        if c != 3:
            raise FrameStoreError(f"{mat_path}: dataset 'images' has shape {images.shape}, "
                                  f"expected (N, 3, W, H)")
        depths = _dataset(f, "depths", mat_path, 3)
        labels = _dataset(f, "labels", mat_path, 3)
        raw_tof = opt.tof_source == "rawDepths"
        tof_ds = _dataset(f, "rawDepths", mat_path, 3) if raw_tof else None
        checked = [("depths", depths), ("labels", labels)] + ([("rawDepths", tof_ds)]
                                                              if raw_tof else [])
        for key, ds in checked:
            if tuple(ds.shape) != (n, w, h):
                raise FrameStoreError(f"{mat_path}: dataset '{key}' has shape {ds.shape}, "
                                      f"expected {(n, w, h)} to match 'images'")
        names = read_names(f, mat_path)
        lut_list, unknown = label_lut(names, opt.class_overrides)
        lut = np.asarray(lut_list, np.uint8)

        if split_path is None:
            splits = {"all": list(range(1, n + 1))}
            report.notes.append("no split file: all frames in sequence 'all'")
        else:
            splits = read_splits(split_path)
        seqs = _select(splits, opt.sequences, n, str(split_path or mat_path))
        store_splits = {seq: [seq] for seq in seqs}
        if opt.val_limit is not None:
            if opt.val_from not in seqs:
                raise ConfigError(f"convert_nyu: val_from '{opt.val_from}' is not a sequence "
                                  f"(sequences are {sorted(seqs)})")
            if "val" in seqs:
                raise ConfigError("convert_nyu: val_limit adds split 'val', but a sequence "
                                  "is already named 'val'")
            n_val = min(int(opt.val_limit), len(seqs[opt.val_from]), opt.limit or 1 << 62)
            store_splits["val"] = [f"{opt.val_from}[0:{n_val}]"]
            report.notes.append(f"split 'val' = the first {n_val} frames of "
                                f"'{opt.val_from}' (val_limit={opt.val_limit})")

        camera = _camera(opt.camera, w, h, report)
        mods = ("rgb", "tof", "conf", "gt", "seg") if raw_tof else ("rgb", "gt", "seg")
        if not raw_tof:
            report.notes.append("tof_source=depths: no tof/conf written; the target is gt "
                                "(hybrid.gt_d_max applies, not the ToF d_max)")
        meta = StoreMeta(
            name=opt.name, camera=camera, modalities=mods,
            rgb_ext=opt.rgb_ext, splits=store_splits, sequences=list(seqs),
            source=f"NYU Depth V2 labelled: {mat_path}",
            extra={"nyu": {"mat": str(mat_path), "split_file": str(split_path),
                           "tof_source": opt.tof_source, "stamps": "none (stamp_ns = 0)",
                           "unknown_names": unknown}},
        )
        hist = np.zeros(len(names) + 1, np.int64)
        with FrameStoreWriter(out, meta, overwrite=opt.overwrite) as writer:
            for seq, idx in seqs.items():
                keep = idx if opt.limit is None else idx[: int(opt.limit)]
                if len(keep) < len(idx):
                    report.dropped["limit"] += len(idx) - len(keep)
                for j, k in enumerate(tqdm(keep, desc=f"nyu {seq}", disable=None)):
                    frame = _read_frame(images, depths, tof_ds, labels, k - 1, mat_path)
                    rgb, gt, tof, lab = frame
                    if int(lab.max()) > len(names):
                        raise FrameStoreError(f"{mat_path}: labels of frame {k} hold value "
                                              f"{int(lab.max())}, but 'names' has only "
                                              f"{len(names)} entries")
                    hist += np.bincount(lab.ravel(), minlength=len(names) + 1)
                    arrays = {"rgb": rgb, "gt": gt, "seg": lut[lab]}
                    if tof is not None:
                        arrays.update(tof=tof, conf=(tof > 0).astype(np.float32))
                    writer.write(seq, j, 0, None, **arrays)
                report.sequences[seq] = len(keep)
                _write_source_index(out / seq, keep)
    _count_classes(report, hist, lut, names, unknown)
    report.write_json(out / REPORT_FILE)
    return report


def _read_frame(images, depths, tof_ds, labels, i: int, path: Path):
    rgb = np.ascontiguousarray(np.asarray(images[i]).transpose(2, 1, 0))
    if rgb.dtype != np.uint8:
        raise FrameStoreError(f"{path}: 'images' has dtype {rgb.dtype}, expected uint8")
    gt = clean_depth(np.asarray(depths[i]).T)
    tof = None if tof_ds is None else clean_depth(np.asarray(tof_ds[i]).T)
    lab = np.ascontiguousarray(np.asarray(labels[i]).T)
    if lab.dtype.kind not in "ui":
        raise FrameStoreError(f"{path}: 'labels' has dtype {lab.dtype}, expected uint16")
    return rgb, gt, tof, lab.astype(np.int64)


def _camera(cfg: dict[str, float], w: int, h: int, report: ConvertReport) -> Camera:
    """The configured intrinsics (with their own width, height), scaled to the images."""
    cam = camera_from_intrinsics(cfg, "convert_nyu.camera", error=ConfigError,
                                 hint="set camera.{width,height,fx,fy,cx,cy}")
    if (cam.width, cam.height) != (w, h):
        report.notes.append(f"intrinsics scaled from {cam.width}x{cam.height} to the "
                            f"images' {w}x{h}")
        cam = scale_camera(cam, (h, w))
    return cam


def _write_source_index(seq_dir: Path, indices: list[int]) -> None:
    """``<seq>/source_index.csv``: frame index -> 1-based index in the .mat file."""
    seq_dir.mkdir(parents=True, exist_ok=True)
    with (seq_dir / "source_index.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["index", "nyu_index"])
        for j, k in enumerate(indices):
            w.writerow([j, k])


def _count_classes(report: ConvertReport, hist: np.ndarray, lut: np.ndarray,
                   names: list[str], unknown: list[str]) -> None:
    per_class = np.bincount(lut, weights=hist, minlength=256).astype(np.int64)
    for cid, cname in enumerate(CLASSES):
        report.counts[f"seg_pixels:{cname}"] = int(per_class[cid])
    report.counts["seg_pixels:ignore"] = int(per_class[IGNORE_INDEX])
    report.counts["unlabelled_pixels"] = int(hist[0])
    unknown_set = set(unknown)
    seen = {n: int(hist[i + 1]) for i, n in enumerate(names) if n in unknown_set and hist[i + 1]}
    report.counts["names"] = len(names)
    report.counts["unknown_names"] = len(unknown)
    report.counts["unknown_names_seen"] = len(seen)
    report.counts["unknown_name_pixels"] = sum(seen.values())
    if seen:
        top = sorted(seen.items(), key=lambda kv: -kv[1])
        listed = ", ".join(f"{n!r} ({p} px)" for n, p in top[:20])
        more = f" and {len(top) - 20} more" if len(top) > 20 else ""
        report.notes.append(f"names not in the class table, mapped to other: {listed}{more}")


# --------------------------------------------------------------------------- CLI


def run(cfg: DictConfig) -> int:
    """``distill data convert-nyu mat=... splits=... out=...``."""
    check_required(cfg, ("mat", "splits", "out"), "convert_nyu")
    opts = to_dataclass(NyuOptions, options_dict(cfg, ("mat", "splits", "out")), "convert_nyu")
    report = convert_nyu(cfg.mat, cfg.splits, cfg.out, opts)
    print(report.table())
    print(f"report: {Path(cfg.out) / REPORT_FILE}")
    return 0
