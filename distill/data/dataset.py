"""Training datasets over frame stores: hybrid targets, resizing, augmentation, mixing.

:class:`FrameDataset` reads one store (or one split of it), builds the paper's hybrid target
(:mod:`distill.data.hybrid`) at the stored resolution, resizes to the training size, applies
the joint augmentation (:mod:`distill.data.augment`) and returns one dict per frame:

=============  =============  ===========================================================
key            shape / type   meaning
=============  =============  ===========================================================
image          (3,H,W) f32    RGB, ImageNet-normalised
tof            (1,H,W) f32    measured ToF depth, metres, 0 invalid (zeros: ``has_tof``)
conf           (1,H,W) f32    ToF confidence in [0, 1] (ones when the store has ToF but no
                              confidence, zeros without ToF)
teacher        (1,H,W) f32    teacher aligned to metres (zeros when ``has_teacher`` is False)
target         (1,H,W) f32    hybrid target depth, metres, 0 = no target
target_mask    (1,H,W) bool   target present
source         (1,H,W) u8     SOURCE_NONE / SOURCE_TOF / SOURCE_TEACHER per pixel
seg            (H,W) i64      class ids, 255 = ignore (255 everywhere without labels)
gt             (1,H,W) f32    true depth, metres, 0 = none (zeros: ``has_gt`` False)
has_tof, has_gt, has_teacher  bool
align_ok       bool           teacher alignment succeeded (True when there is no teacher)
align_rule     str            AlignResult.rule, or ``none`` without a teacher
scale, shift   float          the applied alignment (0 when none)
n_skipped      int            bad frames replaced to produce this item (on_error=skip)
id             str            frame id ``seq/NNNNNN`` of the frame actually returned
=============  =============  ===========================================================

Missing modalities: without a teacher the target is the valid measured depth alone;
without ToF the true depth is the measured depth (NYU-style: direct supervision).

Counting: every failed read is counted once, by the dataset (the store is read in raise
mode): the frame goes to ``bad_frames`` with its reason and is never read again; ``skipped``
counts the items that were replaced because of a bad frame. :meth:`FrameDataset.report`
counts what *this process* did. With DataLoader workers each worker holds its own copy,
so the main process's report stays at zero; the per-item fields ``n_skipped``, ``align_ok``
and ``align_rule`` carry the same information through the batches, and :class:`BatchTally`
sums them exactly whatever ``num_workers`` is.

Augmentation randomness is a pure function of (seed, epoch, index): call ``set_epoch`` once
per epoch (:class:`MixedDataset` does the same for its plan); results do not depend on the
worker count or on the order items are fetched in.
"""

from __future__ import annotations

import logging
import math
import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from distill.config import ConfigError, to_dataclass
from distill.core.classes import IGNORE_INDEX
from distill.core.errors import InputError
from distill.core.glass import GroundRays, camera_ground
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.data.augment import AugConfig, JointAugment, resize_sample
from distill.data.framestore import Frame, FrameRef, FrameStore, FrameStoreError, skip_reason
from distill.data.hybrid import (
    SOURCE_TEACHER,
    SOURCE_TOF,
    AlignResult,
    HybridConfig,
    build_target,
    glass_contact_target,
)

log = logging.getLogger(__name__)

_READ = ("rgb", "tof", "conf", "gt", "teacher", "seg")


def normalize_image(rgb: torch.Tensor) -> torch.Tensor:
    """(3, H, W) uint8 -> float32 ImageNet-normalised."""
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return (rgb.float() / 255.0 - mean) / std


def denormalize_image(image: torch.Tensor) -> np.ndarray:
    """The inverse of :func:`normalize_image` for viewing: (3, H, W) -> (H, W, 3) uint8."""
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    x = ((image.detach().float().cpu() * std + mean).clamp(0, 1) * 255).round().byte()
    return x.permute(1, 2, 0).numpy()


def _seed(key: Sequence[int]) -> int:
    return int(np.random.SeedSequence([int(k) for k in key]).generate_state(1, np.uint64)[0])


class FrameDataset(Dataset):
    """One frame store (optionally one split) as a torch Dataset of training dicts.

    store: a :class:`FrameStore` or its folder. size: (H, W) training size, None keeps the
    stored size. aug: None or a disabled config means no augmentation. on_error: ``raise``,
    or ``skip`` (a bad frame is replaced by the next good one in split order, wrapping
    around, and counted). teacher_kind overrides ``dataset.yaml``'s. lookback: how many
    earlier frames of the sequence are searched for a good alignment when
    ``hybrid.fallback == "last_scale"`` (deterministic, unlike "the last frame served");
    only frames of the same split are used, so validation frames never feed training.

    The dataset does its own error counting: a :class:`FrameStore` opened with
    ``on_error="skip"`` is reopened in raise mode, so that a failure is not counted twice
    (in the store's report and the dataset's).
    """

    def __init__(self, store: FrameStore | str | os.PathLike, split: str | None = None,
                 size: tuple[int, int] | None = (240, 320), aug: AugConfig | None = None,
                 hybrid: HybridConfig | None = None, on_error: str = "raise", seed: int = 0,
                 teacher_kind: str | None = None, lookback: int = 8, name: str | None = None):
        if on_error not in ("raise", "skip"):
            raise InputError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        if isinstance(store, FrameStore):
            self.store = store if store.on_error == "raise" else FrameStore(store.root)
        else:
            self.store = FrameStore(store)
        self.split = split
        self.refs: list[FrameRef] = self.store.frames(split)
        if not self.refs:
            raise FrameStoreError(f"{self.store.root}: split {split!r} holds no frames")
        self.size = tuple(int(v) for v in size) if size is not None else None
        self.aug = aug if aug is not None and aug.enabled else None
        self.augment = JointAugment(self.aug) if self.aug else None
        self.hybrid = hybrid or HybridConfig()
        self.on_error = on_error
        self.seed = int(seed)
        self.epoch = 0
        self.lookback = int(lookback)
        self.name = name or self.store.meta.name
        self.modalities = tuple(m for m in _READ if self.store.has(m))
        kind = teacher_kind or self.store.meta.teacher_kind
        self.teacher_kind = kind if self.store.has("teacher") else None
        self._pos = {s: {fi.index: p for p, fi in enumerate(self.store.frame_infos(s))}
                     for s in self.store.sequences}
        self._in_split = set(self.refs)
        self.counts: Counter[str] = Counter()
        self.bad: dict[str, str] = {}
        self._align_cache: dict[str, AlignResult | None] = {}
        self._grounds: dict[tuple[int, int], GroundRays] = {}
        self.glass_contact = bool(self.hybrid.glass_contact)
        if self.glass_contact:
            height = float(np.asarray(self.store.meta.T_base_camera)[2, 3])
            usable = self.store.has("seg") and height > 0
            if not usable and self.hybrid.glass_contact == "auto":
                self.glass_contact = False
                log.info("%s: no labels (seg) or camera height: glass-aware targets off "
                         "(dataset.hybrid.glass_contact=auto)", self.store.root)
            elif not usable:
                raise InputError(
                    f"{self.store.root}: dataset.hybrid.glass_contact needs labels (seg) and "
                    f"the camera's height above the floor (T_base_camera in dataset.yaml); "
                    f"this store has seg={self.store.has('seg')}, camera height {height} m")

    def _ground(self, shape: tuple[int, int]) -> GroundRays:
        """The glass rule's rays for frames of ``shape`` (the store's camera, scaled)."""
        if shape not in self._grounds:
            cam = self.store.meta.camera
            K = cam.K.copy()
            K[0] *= shape[1] / cam.width
            K[1] *= shape[0] / cam.height
            self._grounds[shape] = camera_ground(K, shape, self.store.meta.T_base_camera)
        return self._grounds[shape]

    def __len__(self) -> int:
        return len(self.refs)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch's augmentation draws (call once per epoch)."""
        self.epoch = int(epoch)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        """``ds[index]`` uses the epoch set by :meth:`set_epoch`; ``ds[(epoch, index)]``
        names it (so persistent loader workers need no per-epoch copy of the dataset)."""
        epoch, index = key if isinstance(key, tuple) else (self.epoch, key)
        return self.load(index, (self.seed, int(epoch), index))

    # ---- reading
    def _try_read(self, ref: FrameRef, modalities: tuple[str, ...]) -> Frame | None:
        """The frame, or None when it is bad and ``on_error == "skip"``.

        A failure is recorded once in :attr:`bad` (message) and the frame is not read again;
        with ``on_error == "raise"`` the error propagates.
        """
        key = str(ref)
        if key in self.bad:
            return None
        try:
            return self.store.read(ref, modalities)
        except FrameStoreError as e:
            if self.on_error == "raise":
                raise
            self.bad[key] = str(e)
            return None

    def _read(self, j: int) -> Frame | None:
        """Frame j, or None (the item is counted as skipped) when it is bad."""
        fr = self._try_read(self.refs[j], self.modalities)
        if fr is None:
            self.counts["skipped"] += 1
            self.counts[f"skipped:{skip_reason(self.bad[str(self.refs[j])])}"] += 1
        return fr

    def _previous_alignment(self, ref: FrameRef) -> AlignResult | None:
        """The nearest earlier frame that aligns well on its own.

        Searched: the ``lookback`` frames before ``ref`` in its sequence, using only those of
        this dataset's split (a frame outside it, e.g. a validation frame, is never read). A
        bad frame raises with ``on_error == "raise"``; in skip mode it is passed over and
        recorded in :attr:`bad` like any other (counted once, in ``lookback_read_errors``,
        when the lookback is the first to find it).
        """
        infos = self.store.frame_infos(ref.seq)
        pos = self._pos[ref.seq][ref.index]
        own = replace(self.hybrid, fallback="skip_teacher")
        mods = tuple(m for m in ("tof", "conf", "gt", "teacher") if m in self.modalities)
        for p in range(pos - 1, max(pos - 1 - self.lookback, -1), -1):
            r = FrameRef(ref.seq, infos[p].index)
            if r not in self._in_split:
                continue
            k = str(r)
            if k not in self._align_cache:
                known_bad = k in self.bad
                fr = self._try_read(r, mods)
                self._align_cache[k] = None
                if fr is None:
                    if not known_bad:
                        self.counts["lookback_read_errors"] += 1
                else:
                    _, al = build_target(fr, self.teacher_kind, own)
                    if al is not None and al.ok:
                        self._align_cache[k] = replace(al, metric=np.zeros((0, 0), np.float32))
            if self._align_cache[k] is not None:
                return self._align_cache[k]
        return None

    # ---- one item
    def load(self, index: int, aug_key: Sequence[int]) -> dict[str, Any]:
        """Item ``index`` with augmentation drawn from ``aug_key`` (non-negative ints)."""
        n = len(self.refs)
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for {n} frames")
        index %= n
        frame = None
        n_skipped = 0
        for step in range(n):
            frame = self._read((index + step) % n)
            if frame is not None:
                break
            n_skipped += 1
        if frame is None:
            example = next(iter(self.bad.values()))
            raise FrameStoreError(f"{self.store.root}: none of the {n} frames of split "
                                  f"{self.split!r} could be read; e.g. {example}")
        target, al = build_target(frame, self.teacher_kind, self.hybrid)
        if al is not None and not al.ok and self.hybrid.fallback == "last_scale":
            target, al = build_target(frame, self.teacher_kind, self.hybrid,
                                      self._previous_alignment(frame.ref))
        self.counts["items"] += 1
        if self.glass_contact and frame.seg is not None:
            self.counts["glass_contact_pixels"] += glass_contact_target(
                target, frame.seg, self._ground(frame.seg.shape), self.hybrid)
        if al is not None:
            self.counts[f"align:{al.rule}"] += 1
            if not al.ok:
                self.counts["align_fallbacks"] += 1
                self.counts[f"align_reason:{al.reason}"] += 1

        h, w = frame.rgb.shape[:2]
        zeros = np.zeros((h, w), np.float32)
        has_tof, has_gt = frame.tof is not None, frame.gt is not None
        has_teacher = al is not None and al.rule != "skip_teacher"
        conf = frame.conf if frame.conf is not None else (
            np.ones((h, w), np.float32) if has_tof else zeros)
        arrays = {
            "image": frame.rgb,
            "tof": frame.tof if has_tof else zeros,
            "conf": conf,
            "teacher": al.metric if has_teacher else zeros,
            "target": target.depth,
            "target_mask": target.mask,
            "source": target.source,
            "gt": frame.gt if has_gt else zeros,
            "seg": frame.seg if frame.seg is not None else np.full((h, w), IGNORE_INDEX,
                                                                    np.uint8),
        }
        if self.size is not None:
            arrays = resize_sample(arrays, self.size)
        t = {k: torch.from_numpy(np.ascontiguousarray(a)) for k, a in arrays.items()}
        t["image"] = t["image"].permute(2, 0, 1).contiguous()
        for k in ("tof", "conf", "teacher", "target", "target_mask", "source", "gt"):
            t[k] = t[k].unsqueeze(0)
        if self.augment is not None:
            g = torch.Generator().manual_seed(_seed(aug_key))
            t = self.augment(t, g)
        t["image"] = normalize_image(t["image"])
        t["seg"] = t["seg"].long()
        t.update({
            "has_tof": has_tof, "has_gt": has_gt, "has_teacher": has_teacher,
            "align_ok": al is None or al.ok,
            "align_rule": al.rule if al is not None else "none",
            "scale": float(al.scale) if al is not None else 0.0,
            "shift": float(al.shift) if al is not None else 0.0,
            "n_skipped": n_skipped,
            "id": str(frame.ref),
        })
        return t

    def report(self) -> dict[str, Any]:
        """Counts of this process (see the module docstring for DataLoader workers)."""
        c = self.counts
        return {
            "name": self.name,
            "split": self.split,
            "frames": len(self.refs),
            "items": c["items"],
            "skipped": c["skipped"],
            "read_errors": len(self.bad),
            "bad_frames": sorted(self.bad),
            "skip_reasons": {k[8:]: v for k, v in sorted(c.items()) if k.startswith("skipped:")},
            "align_fallbacks": c["align_fallbacks"],
            "align": {k[6:]: v for k, v in sorted(c.items()) if k.startswith("align:")},
            "align_reasons": {k[13:]: v for k, v in sorted(c.items())
                              if k.startswith("align_reason:")},
            "lookback_read_errors": c["lookback_read_errors"],
            "scope": f"process {os.getpid()} only; with DataLoader workers use BatchTally",
        }


class BatchTally:
    """Exact totals over collated batches (works with any number of DataLoader workers)."""

    def __init__(self) -> None:
        self.items = 0
        self.skipped = 0
        self.align_fallbacks = 0
        self.align: Counter[str] = Counter()
        self.per_dataset: Counter[str] = Counter()
        self.pixels = torch.zeros(3, dtype=torch.int64)

    def update(self, batch: dict[str, Any]) -> None:
        self.items += len(batch["id"])
        self.skipped += int(torch.as_tensor(batch["n_skipped"]).sum())
        self.align_fallbacks += int((~torch.as_tensor(batch["align_ok"])).sum())
        self.align.update(batch["align_rule"])
        if "dataset" in batch:
            self.per_dataset.update(batch["dataset"])
        self.pixels += torch.bincount(batch["source"].reshape(-1).long(), minlength=3)[:3]

    def report(self) -> dict[str, Any]:
        total = max(int(self.pixels.sum()), 1)
        return {
            "items": self.items,
            "skipped": self.skipped,
            "align_fallbacks": self.align_fallbacks,
            "align": dict(sorted(self.align.items())),
            "per_dataset": dict(sorted(self.per_dataset.items())),
            "target_fraction": {"tof": int(self.pixels[SOURCE_TOF]) / total,
                                "teacher": int(self.pixels[SOURCE_TEACHER]) / total,
                                "none": int(self.pixels[0]) / total},
        }


class MixedDataset(Dataset):
    """Weighted mixture of frame datasets for recipes that mix domains.

    Each epoch draws ``length`` items (default: the sum of the lengths): the dataset of each
    position with probability ``weights / sum(weights)``, then frames of that dataset from
    fresh random permutations (no frame repeats before all were used). The plan depends only
    on (seed, epoch): call :meth:`set_epoch` once per epoch. Items gain ``dataset`` (name)
    and ``dataset_index``.
    """

    def __init__(self, datasets: Sequence[FrameDataset], weights: Sequence[float],
                 length: int | None = None, seed: int = 0):
        if not datasets or len(datasets) != len(weights):
            raise InputError(f"MixedDataset: need one weight per dataset, got {len(datasets)} "
                             f"datasets and {len(weights)} weights")
        w = np.asarray(weights, dtype=np.float64)
        if not (np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() > 0):
            raise InputError(f"MixedDataset: weights must be >= 0 with a positive sum, "
                             f"got {list(weights)}")
        self.datasets = list(datasets)
        self.weights = w / w.sum()
        names: list[str] = []
        for d in self.datasets:
            name, k = d.name, 1
            while name in names:
                k += 1
                name = f"{d.name}#{k}"
            names.append(name)
        self.names = names
        self.length = int(length) if length is not None else sum(len(d) for d in datasets)
        if self.length <= 0:
            raise InputError(f"MixedDataset: length must be positive, got {self.length}")
        self.seed = int(seed)
        self.served: Counter[str] = Counter()
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Draw the epoch's plan of (dataset, frame) pairs."""
        self.epoch = int(epoch)
        rng = np.random.default_rng([self.seed, self.epoch])
        self._which = rng.choice(len(self.datasets), size=self.length, p=self.weights)
        self._index = np.zeros(self.length, np.int64)
        for k, d in enumerate(self.datasets):
            pos = np.flatnonzero(self._which == k)
            reps = math.ceil(len(pos) / len(d)) if len(pos) else 0
            perm = [rng.permutation(len(d)) for _ in range(reps)]
            if perm:
                self._index[pos] = np.concatenate(perm)[:len(pos)]

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        """``ds[i]`` in the epoch set by :meth:`set_epoch`, or ``ds[(epoch, i)]``."""
        if isinstance(key, tuple):
            epoch, i = key
            if int(epoch) != self.epoch:
                self.set_epoch(int(epoch))  # the plan is a pure function of (seed, epoch)
        else:
            i = key
        if not -self.length <= i < self.length:
            raise IndexError(f"index {i} out of range for {self.length} items")
        i %= self.length
        k, j = int(self._which[i]), int(self._index[i])
        item = self.datasets[k].load(j, (self.seed, self.epoch, i, k, 1))
        item["dataset"] = self.names[k]
        item["dataset_index"] = k
        self.served[self.names[k]] += 1
        return item

    def planned(self) -> dict[str, int]:
        """Items of each dataset in this epoch's plan."""
        counts = np.bincount(self._which, minlength=len(self.datasets))
        return {n: int(c) for n, c in zip(self.names, counts, strict=True)}

    def report(self) -> dict[str, Any]:
        return {
            "epoch": self.epoch,
            "length": self.length,
            "weights": {n: float(w) for n, w in zip(self.names, self.weights, strict=True)},
            "planned": self.planned(),
            "served": {n: self.served[n] for n in self.names},
            "datasets": {n: d.report() for n, d in zip(self.names, self.datasets, strict=True)},
        }


# --------------------------------------------------------------------------- config


@dataclass
class LoaderConfig:
    """DataLoader options (``dataset.loader``)."""

    batch_size: int = 16
    num_workers: int = 2
    pin_memory: bool = False
    drop_last: bool = True         # training always drops it (the trainer refuses false)
    persistent_workers: bool = True  # keep workers between epochs (training refuses false)


@dataclass
class DatasetConfig:
    """The ``dataset`` config section (``conf/dataset/default.yaml``).

    ``split`` is the split trained on, ``val_split`` the split the trainer validates on
    (``build_dataset(cfg, split=cfg.val_split)``); ``loader`` holds :class:`LoaderConfig`
    fields, checked by :func:`build_dataset` so that a typo fails before any data is read.
    """

    path: str | None = None
    split: str | None = "train"
    val_split: str | None = "val"
    size: tuple[int, int] | None = (240, 320)
    on_error: str = "raise"
    seed: int = 0
    lookback: int = 8
    teacher_kind: str | None = None
    mix: list[dict[str, Any]] = field(default_factory=list)
    mix_length: int | None = None
    hybrid: dict[str, Any] = field(default_factory=dict)
    loader: dict[str, Any] = field(default_factory=dict)


def build_dataset(cfg: Any, aug: Any = None, split: str | None = None,
                  ) -> FrameDataset | MixedDataset:
    """A dataset from the ``dataset`` config section (and an ``aug`` section or config).

    ``split`` overrides ``cfg.split`` (e.g. ``cfg.val_split``). ``cfg.loader`` is validated
    here (unknown keys raise ConfigError) and used by :func:`make_loader`. With ``mix`` (a list of
    ``{path, weight[, split]}``) the result is a :class:`MixedDataset`, else one store.
    """
    dc = to_dataclass(DatasetConfig, cfg, "dataset")
    hyb = to_dataclass(HybridConfig, dc.hybrid, "dataset.hybrid")
    to_dataclass(LoaderConfig, dc.loader, "dataset.loader")   # fail early on a typo
    aug_cfg = aug if isinstance(aug, AugConfig) else (
        to_dataclass(AugConfig, aug, "aug") if aug is not None else None)
    split = split if split is not None else dc.split
    size = tuple(dc.size) if dc.size is not None else None

    def one(path: str, sp: str | None) -> FrameDataset:
        if not path:
            raise ConfigError("dataset.path: set it to a frame store folder (or use mix)")
        return FrameDataset(Path(path), split=sp, size=size, aug=aug_cfg, hybrid=hyb,
                            on_error=dc.on_error, seed=dc.seed, teacher_kind=dc.teacher_kind,
                            lookback=dc.lookback)

    if not dc.mix:
        return one(dc.path, split)
    parts, weights = [], []
    for n, entry in enumerate(dc.mix):
        unknown = set(entry) - {"path", "weight", "split"}
        if unknown or "path" not in entry:
            raise ConfigError(f"dataset.mix[{n}]: expected keys path, weight, split; "
                              f"got {sorted(entry)}")
        parts.append(one(entry["path"], entry.get("split", split)))
        weights.append(float(entry.get("weight", 1.0)))
    return MixedDataset(parts, weights, length=dc.mix_length, seed=dc.seed)


def make_loader(dataset: Dataset, loader: LoaderConfig | Any = None, shuffle: bool = True,
                seed: int = 0) -> DataLoader:
    """A DataLoader with the ``dataset.loader`` options; shuffling is seeded."""
    lc = loader if isinstance(loader, LoaderConfig) else to_dataclass(
        LoaderConfig, loader, "dataset.loader")
    return DataLoader(dataset, batch_size=lc.batch_size, shuffle=shuffle,
                      num_workers=lc.num_workers, pin_memory=lc.pin_memory,
                      drop_last=lc.drop_last,
                      persistent_workers=lc.persistent_workers and lc.num_workers > 0,
                      generator=torch.Generator().manual_seed(int(seed)))
