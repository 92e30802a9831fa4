"""``distill label``: run a teacher over a frame store and write its raw output as labels.

Writes ``<seq>/teacher/NNNNNN.npy`` (float16, the frame's resolution) for every frame (or
one split), in batches with a progress bar, then records the teacher's kind and name in
``dataset.yaml`` (modality ``teacher``). It resumes: frames that already have a label from
the same teacher are skipped, unless ``overwrite=true``. While labelling, ``label.json`` in
the store names the teacher at work; labels of a *different* teacher (kind or name) are never
mixed in: that needs ``overwrite=true``, which first withdraws the old labels from
``dataset.yaml`` so no reader sees a half-replaced set.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from distill.config import ConfigError, to_dataclass
from distill.data.framestore import FrameStore, write_meta
from distill.teachers.base import Teacher, TeacherInput

FLOAT16_MAX = float(np.finfo(np.float16).max)


def build_teacher(cfg: Any) -> Teacher:
    """A teacher from the ``teacher`` config section (``conf/teacher/*.yaml``)."""
    c = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    kind = c.get("type")
    if kind not in ("onnx", "hf", "sim"):
        raise ConfigError(f"teacher.type: expected onnx, hf or sim, got {kind!r}")
    if kind == "sim":
        from distill.data.synthetic.teacher import TeacherSimConfig
        from distill.teachers.sim_teacher import SimTeacher

        return SimTeacher(to_dataclass(TeacherSimConfig, c.get("sim"), "teacher.sim"),
                          int(c.get("seed", 0)))
    spec = to_dataclass(TeacherInput, c.get("input"), "teacher.input")
    if not c.get("path") or c.get("path") == "???":
        raise ConfigError(f"teacher.path: give the {kind} model's location")
    if kind == "onnx":
        from distill.teachers.onnx_teacher import OnnxTeacher

        return OnnxTeacher(c["path"], str(c.get("kind")), spec, c.get("output"),
                           name=c.get("name"))
    from distill.teachers.hf_teacher import HFTeacher

    return HFTeacher(c["path"], str(c.get("kind")), spec, str(c.get("device", "cpu")),
                     c.get("name"), bool(c.get("from_preprocessor", True)))


def _encode(raw: np.ndarray, where: str) -> tuple[np.ndarray, int]:
    """float16 labels; returns (labels, number of values that were not finite or clipped)."""
    bad = ~np.isfinite(raw) | (np.abs(raw) > FLOAT16_MAX)
    out = np.where(bad, np.nan, raw).astype(np.float16)
    return out, int(bad.sum())


def label(store_path: str | Path, teacher: Teacher, batch_size: int = 8,
          overwrite: bool = False, split: str | None = None, progress: bool = True
          ) -> dict[str, Any]:
    """Label ``store_path`` with ``teacher``; returns counts and throughput."""
    root = Path(store_path)
    store = FrameStore(root)
    marker = root / "label.json"
    me = {"kind": teacher.kind, "name": teacher.name}
    meta = store.meta
    same_done = meta.teacher_kind == teacher.kind and meta.teacher_name == teacher.name
    busy = json.loads(marker.read_text()) if marker.is_file() else None
    if not overwrite:
        if busy is not None and busy != me:
            raise ConfigError(f"{root}: labelling with {busy} was interrupted; finish it with "
                              f"that teacher or pass overwrite=true")
        if meta.teacher_kind is not None and not same_done and busy is None:
            raise ConfigError(f"{root}: has labels of teacher {meta.teacher_name!r} "
                              f"({meta.teacher_kind}); pass overwrite=true to replace them")
    if overwrite and "teacher" in meta.modalities:
        # withdraw the old labels first: no reader mixes old and new ones
        meta = replace(meta, modalities=tuple(m for m in meta.modalities if m != "teacher"),
                       teacher_kind=None, teacher_name=None)
        write_meta(root, meta)
    marker.write_text(json.dumps(me))
    store = FrameStore(root)
    refs = store.frames(split)
    todo = [r for r in refs if overwrite or not store.path(r, "teacher").is_file()]
    counts = {"frames": len(refs), "labelled": 0, "kept": len(refs) - len(todo),
              "nonfinite_values": 0}
    t0 = time.perf_counter()
    mods = ("rgb", *teacher.needs)
    bar = tqdm(total=len(todo), desc=f"label {teacher.name}", unit="frame", disable=not progress)
    for i in range(0, len(todo), batch_size):
        chunk = todo[i:i + batch_size]
        frames = [store.read(r, mods) for r in chunk]
        sizes = {f.rgb.shape for f in frames}
        groups = [frames] if len(sizes) == 1 else [[f] for f in frames]
        for group in groups:
            raw = teacher.predict(np.stack([f.rgb for f in group]), group)
            for fr, r in zip(group, raw, strict=True):
                labels, nbad = _encode(r, str(fr.ref))
                path = store.path(fr.ref, "teacher")
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".tmp.npy")
                np.save(tmp, labels)
                tmp.replace(path)  # a killed run never leaves a torn label behind
                counts["labelled"] += 1
                counts["nonfinite_values"] += nbad
        bar.update(len(chunk))
    bar.close()
    wall = time.perf_counter() - t0
    meta = FrameStore(root).meta
    meta = replace(meta, modalities=tuple(dict.fromkeys((*meta.modalities, "teacher"))),
                   teacher_kind=teacher.kind, teacher_name=teacher.name)
    if split is None or all(FrameStore(root).path(r, "teacher").is_file()
                            for r in FrameStore(root).frames(None)):
        write_meta(root, meta)
        marker.unlink(missing_ok=True)
    counts.update({"seconds": wall, "frames_per_s": counts["labelled"] / wall if wall > 0
                   else None, "teacher": me, "store": str(root)})
    return counts


def run(cfg: DictConfig) -> int:
    teacher = build_teacher(cfg.teacher)
    res = label(str(cfg.store), teacher, int(cfg.batch_size), bool(cfg.overwrite),
                cfg.get("split"), bool(cfg.get("progress", True)))
    rate = f"{res['frames_per_s']:.1f} frames/s" if res["frames_per_s"] else "-"
    print(f"{res['store']}: {res['labelled']} frames labelled, {res['kept']} kept "
          f"(of {res['frames']}) with {teacher.name} ({teacher.kind}); {rate}; "
          f"{res['nonfinite_values']} non-finite values stored as NaN")
    if res["labelled"] + res["kept"] < res["frames"]:
        print("labels are incomplete; dataset.yaml lists them once every frame has one")
    return 0
