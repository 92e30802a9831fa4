"""Checkpoints: one file, written atomically, loaded with ``weights_only=True``.

A checkpoint holds everything needed to continue a run exactly (model, optimizer, scheduler,
scaler, EMA, the loss's Kendall parameters, epoch, step, RNG states, the sampler position),
plus the resolved config and the code version. Saving writes a temporary file in the same
folder, flushes it to disk and renames it over the old one, so a crash mid-write leaves the
previous checkpoint intact. Every load error names the file and what is wrong with it.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from distill.core.errors import InputError

FORMAT = "bootstrap-distill-checkpoint"
VERSION = 1


class CheckpointError(InputError):
    """A checkpoint is missing, truncated, not a checkpoint, or of another architecture."""


def save(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` (plus the format marker) atomically to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save({"format": FORMAT, "version": VERSION, **state}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        try:  # make the rename itself durable
            fd = os.open(path.parent, os.O_RDONLY)
            os.fsync(fd)
            os.close(fd)
        except OSError:
            pass
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load(path: str | os.PathLike) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save` (``weights_only=True``, on the CPU)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file is missing")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - truncation shows up as many exception types
        if "Weights only load failed" in str(e):
            why = ("it holds Python objects beyond tensors, which a safe (weights_only) load "
                   "refuses: not a checkpoint written by distill train")
        else:
            why = "truncated, or not a torch file"
        raise CheckpointError(f"{path}: not a readable checkpoint ({why}; "
                              f"{path.stat().st_size} bytes)") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a bootstrap-distill checkpoint (no '{FORMAT}' "
                              f"marker); a bare state dict goes to model.pretrained instead")
    if state.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {state.get('version')} is not "
                              f"supported (expected {VERSION})")
    return state


def load_weights(model: torch.nn.Module, state: dict[str, Any], path: str | os.PathLike,
                 key: str = "model") -> tuple[list[str], list[str]]:
    """Load weights only (``init_from``); returns (missing, unexpected) keys.

    Keys that exist in both but differ in shape mean another architecture: that is an error
    naming the first few, never a silent partial load.
    """
    weights = state.get(key)
    if not isinstance(weights, dict):
        raise CheckpointError(f"{path}: holds no '{key}' weights")
    own = model.state_dict()
    wrong = [f"{k} {tuple(v.shape)} vs {tuple(own[k].shape)}" for k, v in weights.items()
             if k in own and tuple(v.shape) != tuple(own[k].shape)]
    if wrong:
        raise CheckpointError(f"{path}: weights of another architecture ({len(wrong)} tensors "
                              f"differ in shape, e.g. {wrong[:3]}); check model= / backbone")
    result = model.load_state_dict(weights, strict=False)
    if len(result.missing_keys) == len(own):
        raise CheckpointError(f"{path}: none of its {len(weights)} tensors match this model "
                              f"(another architecture?)")
    return list(result.missing_keys), list(result.unexpected_keys)


def rng_state() -> dict[str, Any]:
    """Python, NumPy and torch (CPU, and CUDA when present) RNG states, checkpoint-safe."""
    # the legacy global NumPy RNG is saved on purpose: third-party code may draw from it
    np_state = np.random.get_state()  # noqa: NPY002
    py_version, py_state, py_gauss = random.getstate()
    state = {"python": list(py_state), "python_version": py_version, "python_gauss": py_gauss,
             "numpy": {"key": torch.from_numpy(np_state[1].astype(np.int64)), "pos": np_state[2],
                       "has_gauss": np_state[3], "gauss": np_state[4]},
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate((state["python_version"], tuple(int(v) for v in state["python"]),
                     state["python_gauss"]))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["key"].numpy().astype(np.uint32), int(n["pos"]),  # noqa: NPY002
                         int(n["has_gauss"]), float(n["gauss"])))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def keep_top_k(folder: Path, scores: list[tuple[float, str]], k: int, mode: str
               ) -> list[tuple[float, str]]:
    """Delete all but the ``k`` best scored checkpoints in ``folder``; returns the kept list
    (one entry per file: a re-scored file keeps its latest score)."""
    latest = {name: score for score, name in scores}
    ranked = sorted(((v, n) for n, v in latest.items()), key=lambda s: s[0],
                    reverse=(mode == "max"))
    for _, name in ranked[k:]:
        (folder / name).unlink(missing_ok=True)
    return ranked[:k]


@dataclass
class LoadedStudent:
    """A student rebuilt from a checkpoint, in eval mode on ``device``."""

    student: torch.nn.Module
    config: Any                  # the run's resolved config (an OmegaConf DictConfig)
    weights: str                 # "ema" or "model": which weights were loaded
    step: int                    # the training step it was saved at
    input_size: tuple[int, int] | None   # dataset.size of the run: what the model saw
    device: torch.device


def load_student(path: str | os.PathLike, device: str = "cpu", weights: str = "auto"
                 ) -> LoadedStudent:
    """Rebuild the student of a training checkpoint from its own config and load its
    weights (``weights``: auto = EMA if saved, else model; ema; model). Loading a model is
    the checkpoint's business, so evaluation, export and the runtime's torch backend all
    come here."""
    from omegaconf import OmegaConf

    from distill.config import ConfigError, as_size, to_dataclass
    from distill.models import StudentConfig, build_student

    path = Path(path)
    state = load(path)
    if not state.get("config"):
        raise CheckpointError(f"{path}: holds no training config, so the student cannot be "
                              f"rebuilt")
    cfg = OmegaConf.create(state["config"])
    student = build_student(to_dataclass(StudentConfig, cfg.model, f"{path}: model"))
    if weights not in ("auto", "model", "ema"):
        raise ConfigError(f"weights: expected auto, model or ema, got {weights!r}")
    use_ema = weights == "ema" or (weights == "auto" and state.get("ema") is not None)
    if use_ema:
        if state.get("ema") is None:
            raise CheckpointError(f"{path}: holds no EMA weights (weights=ema)")
        ema = {k.removeprefix("module."): v for k, v in state["ema"].items()
               if k.startswith("module.")}
        missing, _ = load_weights(student, {"model": ema}, path)
    else:
        missing, _ = load_weights(student, state, path)
    if missing:
        raise CheckpointError(f"{path}: {len(missing)} weights missing for "
                              f"{cfg.model.backbone}, e.g. {missing[:3]}")
    dev = torch.device(device)
    student.to(dev).eval()
    input_size = as_size(cfg.get("dataset", {}).get("size"), f"{path}: dataset.size")
    step = int((state.get("state") or {}).get("step", 0))
    return LoadedStudent(student, cfg, "ema" if use_ema else "model", step, input_size, dev)


def resolve(value: str, runs_root: str | os.PathLike, experiment: str, key: str) -> Path:
    """``value`` of config key ``key`` as a checkpoint file: a path, or the name of a phase
    of ``experiment`` (:func:`phase_checkpoint`). The error says which was looked for."""
    p = Path(value)
    if p.is_file():
        return p
    looks_like_file = p.suffix in (".pt", ".pth", ".ckpt") or len(p.parts) > 1
    if looks_like_file:
        raise CheckpointError(f"{key}={value}: no such checkpoint file")
    exp = Path(runs_root) / experiment
    found = phase_checkpoint(exp / value)
    if found is None:
        phases = sorted(d.name for d in exp.iterdir() if phase_checkpoint(d)) \
            if exp.is_dir() else []
        raise CheckpointError(
            f"{key}={value}: neither a checkpoint file nor a phase of experiment {experiment} "
            f"with checkpoints (phases with checkpoints in {exp}: "
            f"{', '.join(phases) if phases else 'none'})")
    return found


def phase_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The checkpoint a finished phase is known by: its ``checkpoints/best.pt``, else
    ``checkpoints/last.pt``; None when it has neither. The one rule for phase names, used by
    ``init_from``, ``distill export checkpoint=<phase>`` and the ablation's evaluation."""
    folder = Path(run_dir) / "checkpoints"
    for name in ("best.pt", "last.pt"):
        if (folder / name).is_file():
            return folder / name
    return None
