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
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from distill.config import ConfigError, to_dataclass
from distill.data.distributed import (
    DistInfo,
    all_reduce_sum,
    barrier,
    cleanup,
    rank_device,
    setup,
)
from distill.data.framestore import FrameStore, write_meta
from distill.data.shard import Shard, ShareProgress, resolve_shard
from distill.teachers.base import Teacher, TeacherInput

FLOAT16_MAX = float(np.finfo(np.float16).max)


def onnx_providers(device: str) -> list[Any]:
    """ONNX Runtime's providers for ``teacher.device``: the CPU's, or CUDA's on that GPU
    (onnxruntime-gpu must be installed: a clear error where it is not)."""
    if not device.startswith("cuda"):
        return ["CPUExecutionProvider"]
    import onnxruntime as ort

    if "CUDAExecutionProvider" not in ort.get_available_providers():
        raise ConfigError(f"teacher.device={device}: this onnxruntime has no CUDA provider "
                          f"(it has {ort.get_available_providers()}); install "
                          f"onnxruntime-gpu or use teacher.device=cpu")
    gpu = int(device.split(":")[1]) if ":" in device else 0
    return [("CUDAExecutionProvider", {"device_id": gpu}), "CPUExecutionProvider"]


def build_teacher(cfg: Any, local_rank: int | None = None) -> Teacher:
    """A teacher from the ``teacher`` config section (``conf/teacher/*.yaml``); under
    torchrun ``local_rank`` puts ``device: cuda`` on the rank's own GPU."""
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
                           onnx_providers(rank_device(str(c.get("device", "cpu")), local_rank)),
                           name=c.get("name"), threads=c.get("threads"))
    from distill.teachers.hf_teacher import HFTeacher

    return HFTeacher(c["path"], str(c.get("kind")), spec,
                     rank_device(str(c.get("device", "cpu")), local_rank),
                     c.get("name"), bool(c.get("from_preprocessor", True)))


def _encode(raw: np.ndarray) -> tuple[np.ndarray, int]:
    """float16 labels; returns (labels, number of values that were not finite or clipped)."""
    bad = ~np.isfinite(raw) | (np.abs(raw) > FLOAT16_MAX)
    out = np.where(bad, np.nan, raw).astype(np.float16)
    return out, int(bad.sum())


def _check_guard(root: Path, meta: Any, busy: dict | None, me: dict, overwrite: bool) -> None:
    """Never mix two teachers' labels: an interrupted run of another teacher, or a finished
    one, needs ``overwrite=true``."""
    if overwrite:
        return
    same_done = meta.teacher_kind == me["kind"] and meta.teacher_name == me["name"]
    if busy is not None and busy != me:
        raise ConfigError(f"{root}: labelling with {busy} was interrupted; finish it with "
                          f"that teacher or pass overwrite=true")
    if meta.teacher_kind is not None and not same_done and busy is None:
        raise ConfigError(f"{root}: has labels of teacher {meta.teacher_name!r} "
                          f"({meta.teacher_kind}); pass overwrite=true to replace them")


def _write_label(store: FrameStore, ref: Any, raw: np.ndarray) -> int:
    """One frame's label, atomically (a killed run never leaves a torn label behind); the
    number of values stored as NaN."""
    labels, nbad = _encode(raw)
    path = store.path(ref, "teacher")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, labels)
    tmp.replace(path)
    return nbad


def label(store_path: str | Path, teacher: Teacher, batch_size: int = 8,
          overwrite: bool = False, split: str | None = None, progress: bool = True,
          shard: Shard | None = None, info: DistInfo | None = None) -> dict[str, Any]:
    """Label ``store_path`` with ``teacher`` (this process's ``shard`` of the frames; all of
    them by default); returns counts and throughput, summed over the ranks under
    ``torchrun`` (``info``)."""
    root = Path(store_path)
    shard, info = shard or Shard(), info or DistInfo()
    store = FrameStore(root)
    marker = root / "label.json"
    me = {"kind": teacher.kind, "name": teacher.name}
    meta = store.meta
    _check_guard(root, meta, json.loads(marker.read_text()) if marker.is_file() else None,
                 me, overwrite)
    barrier(info)   # every rank has read the store before rank 0 changes it
    if info.main:
        if overwrite and "teacher" in meta.modalities:
            # withdraw the old labels first: no reader mixes old and new ones
            meta = replace(meta, modalities=tuple(m for m in meta.modalities
                                                  if m != "teacher"),
                           teacher_kind=None, teacher_name=None)
            write_meta(root, meta)
        for old in (root / SHARES).glob("*.json"):   # another teacher's shard records
            if json.loads(old.read_text())["teacher"] != me:
                old.unlink()
        marker.write_text(json.dumps(me))
    barrier(info)
    store = FrameStore(root)
    refs = store.frames(split)
    mine = shard.batches(refs, batch_size)
    todo = [t for t in ([r for r in b if overwrite or not store.path(r, "teacher").is_file()]
                        for b in mine) if t]
    share = sum(len(b) for b in mine)
    n_todo = sum(len(b) for b in todo)
    counts = {"frames": len(refs), "share": share, "labelled": 0, "kept": share - n_todo,
              "nonfinite_values": 0}
    t0 = time.perf_counter()
    mods = ("rgb", *teacher.needs)
    bar = ShareProgress(root, shard, info, n_todo, f"label {teacher.name}", progress)
    for batch in todo:
        frames = [store.read(r, mods) for r in batch]
        sizes = {f.rgb.shape for f in frames}
        groups = [frames] if len(sizes) == 1 else [[f] for f in frames]
        for group in groups:
            raw = teacher.predict(np.stack([f.rgb for f in group]), group)
            for fr, r in zip(group, raw, strict=True):
                counts["nonfinite_values"] += _write_label(store, fr.ref, r)
                counts["labelled"] += 1
        bar.update(len(batch))
    bar.wait()
    if shard.launcher == "shard":
        record_share(root, shard, me, counts)
    barrier(info)   # every rank's labels are on disk
    wall = time.perf_counter() - t0
    bar.close()
    keys = ("share", "labelled", "kept", "nonfinite_values")
    if info.enabled:
        total = all_reduce_sum(np.array([counts[k] for k in keys], np.float64), info)
        counts.update({k: int(round(v)) for k, v in zip(keys, total, strict=True)})
    if info.main and shard.launcher != "shard" and split is None:
        shutil.rmtree(root / SHARES, ignore_errors=True)   # this pass covered every frame
    counts["finalized"], counts["waiting"] = (finalize(root, me) if info.main
                                              else (False, ""))
    counts.update({"seconds": wall, "frames_per_s": counts["labelled"] / wall if wall > 0
                   else None, "teacher": me, "store": str(root), "shard": shard.name,
                   "launcher": shard.launcher})
    return counts


SHARES = ".label_shares"   # in the store: one record per finished shard=k/n


def record_share(root: Path, shard: Shard, me: dict, counts: dict[str, Any]) -> None:
    """Say that shard ``k/n`` has labelled its share with teacher ``me``."""
    folder = root / SHARES
    folder.mkdir(exist_ok=True)
    tmp = folder / f"{shard.name}.json.tmp"
    tmp.write_text(json.dumps({"teacher": me, "index": shard.index, "count": shard.count,
                               "labelled": counts["labelled"], "kept": counts["kept"]}))
    tmp.replace(folder / f"{shard.name}.json")


def _shares_waiting(root: Path, me: dict) -> str:
    """'' when no shard=k/n record names ``me`` (one process labelled it all) or one whole
    set of them does; else the shares still missing. With ``overwrite=true`` the frames of
    a shard not yet run still hold the old teacher's labels: only the records tell."""
    folder = root / SHARES
    records = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] \
        if folder.is_dir() else []
    by_count: dict[int, set[int]] = {}
    for r in records:
        if r["teacher"] == me:
            by_count.setdefault(int(r["count"]), set()).add(int(r["index"]))
    if not by_count or any(len(done) == n for n, done in by_count.items()):
        return ""
    missing = [f"{k}/{n}" for n, done in sorted(by_count.items()) for k in range(n)
               if k not in done]
    return f"shards {', '.join(missing)} have not finished"


def finalize(root: str | Path, me: dict | None = None) -> tuple[bool, str]:
    """Record the teacher in ``dataset.yaml`` once every frame of the store has its label
    (and, after ``shard=k/n`` runs, every shard of one set has finished with this teacher);
    ``me`` defaults to the teacher named in ``label.json``. Returns (done, what is missing)."""
    root = Path(root)
    marker = root / "label.json"
    if me is None:
        if not marker.is_file():
            raise ConfigError(f"{root}: no labelling to finalize (label.json is missing: "
                              f"no teacher is at work on this store)")
        me = json.loads(marker.read_text())
    store = FrameStore(root)
    missing = [r for r in store.frames(None) if not store.path(r, "teacher").is_file()]
    if missing:
        return False, (f"{len(missing)} of {len(store)} frames have no label yet (the "
                       f"first: {missing[0].seq}/{missing[0].index:06d})")
    waiting = _shares_waiting(root, me)
    if waiting:
        return False, waiting
    meta = store.meta
    write_meta(root, replace(meta, modalities=tuple(dict.fromkeys((*meta.modalities,
                                                                    "teacher"))),
                             teacher_kind=me["kind"], teacher_name=me["name"]))
    marker.unlink(missing_ok=True)
    shutil.rmtree(root / SHARES, ignore_errors=True)
    return True, ""


def run(cfg: DictConfig) -> int:
    """``distill label``: one process, one ``shard=k/n`` of several, or a rank under
    ``torchrun``; ``finalize=true`` only records the teacher once every frame has a label."""
    store = str(cfg.store)
    if bool(cfg.get("finalize", False)):
        done, waiting = finalize(store)
        print(f"{store}: teacher recorded in dataset.yaml" if done else
              f"{store}: not finalized: {waiting}")
        return 0 if done else 1
    info = setup("cuda" if str(cfg.teacher.get("device", "cpu")).startswith("cuda")
                 else "cpu")
    try:
        shard = resolve_shard(cfg.get("shard"), info.rank, info.world_size)
        teacher = build_teacher(cfg.teacher, info.local_rank if info.enabled else None)
        res = label(store, teacher, int(cfg.batch_size), bool(cfg.overwrite),
                    cfg.get("split"), bool(cfg.get("progress", True)), shard, info)
    finally:
        cleanup(info)
    if not info.main:
        return 0
    rate = f"{res['frames_per_s']:.2f} frames/s" if res["frames_per_s"] else "-"
    who = {"torchrun": f" over {shard.count} ranks", "shard": f" (shard {shard.index}/"
           f"{shard.count}: {res['share']} frames)"}.get(shard.launcher, "")
    print(f"{res['store']}: {res['labelled']} frames labelled, {res['kept']} kept "
          f"(of {res['frames']}){who} with {teacher.name} ({teacher.kind}) in "
          f"{res['seconds']:.1f} s; {rate}; {res['nonfinite_values']} non-finite values "
          f"stored as NaN")
    if not res["finalized"]:
        print(f"labels are incomplete ({res['waiting']}); dataset.yaml lists the teacher "
              f"once every frame has one (the last shard to finish records it, or "
              f"distill label store={store} finalize=true)")
    return 0
