"""Where a training run starts: every state from a checkpoint (``resume``), weights only
(``init_from``), or nothing; and the counters every checkpoint holds (:class:`TrainState`)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from distill.config import ConfigError
from distill.data.distributed import broadcast_object
from distill.models import checkpoint as ckpt

log = logging.getLogger("distill.train.trainer")


@dataclass
class TrainState:
    """Counters saved in every checkpoint."""

    step: int = 0  # batches consumed (optimizer steps + skipped non-finite steps)
    skipped_nonfinite: int = 0
    nonfinite_in_row: int = 0
    best: float | None = None
    top_k: list[tuple[float, str]] = field(default_factory=list)
    last_val_step: int = -1  # validation runs at most once per step (also across a resume)


def resume_path(run: Any) -> Path | None:
    """The checkpoint ``resume`` names for ``run`` (the trainer's ``TrainingRun``). Rank 0
    decides, so all ranks agree without a shared disk: ``auto`` is last.pt when it exists,
    ``never`` refuses a folder with checkpoints."""
    resume, ck_dir = str(run.cfg.get("resume", "auto")), run.ck_dir
    path = None
    if resume == "auto":
        path = ck_dir / "last.pt" if (ck_dir / "last.pt").is_file() else None
    elif resume in ("never", "none", ""):
        if run.info.main and any(ck_dir.glob("*.pt")):
            raise ConfigError(f"resume={resume}: {ck_dir} holds checkpoints of an earlier run; "
                              f"use resume=auto, or another experiment/phase (or delete them)")
    else:
        path = Path(resume)
    return broadcast_object(path, run.info)


def restore(run: Any) -> None:
    """Resume every state from a checkpoint (``resume``), or load weights only
    (``init_from``), into a built run."""
    path = resume_path(run)
    if path is None:
        if run.cfg.get("init_from"):
            init = ckpt.resolve(str(run.cfg.init_from), run.cfg.runs_root,
                                str(run.cfg.experiment), "init_from")
            missing, unexpected = ckpt.load_weights(run.student, ckpt.load(init), init)
            run.report["init_from"] = {"path": str(init), "missing": missing,
                                       "unexpected": unexpected}
            if run.info.main:
                log.info(f"init_from {init}: {len(missing)} missing, {len(unexpected)} unexpected "
                      f"keys" + (f" (missing: {missing[:5]})" if missing else ""))
        return
    s = ckpt.load(path)
    saved = s.get("layout", {})
    if saved and saved != run.layout:
        raise ConfigError(f"{path}: saved with {saved}, this run has {run.layout}; a resume "
                          f"must keep the batch size, process count and data set (use "
                          f"init_from= to start a new run from these weights)")
    missing, unexpected = ckpt.load_weights(run.student, s, path)
    if missing or unexpected:
        raise ckpt.CheckpointError(f"{path}: does not match this model exactly (missing "
                                   f"{missing[:3]}, unexpected {unexpected[:3]})")
    run.objective.load_state_dict(s["objective"])
    run.optimizer.load_state_dict(s["optimizer"])
    run.scheduler.load_state_dict(s["scheduler"])
    if s["scaler"]:  # an empty state: saved with the scaler off (CPU, bf16, fp32)
        run.scaler.load_state_dict(s["scaler"])
    if run.ema is not None and s.get("ema") is not None:
        run.ema.load_state_dict(s["ema"])
    st = s["state"]
    run.state = TrainState(int(st["step"]), int(st["skipped_nonfinite"]),
                           int(st["nonfinite_in_row"]), st["best"],
                           [(float(a), str(b)) for a, b in st["top_k"]],
                           int(st.get("last_val_step", -1)))
    ckpt.set_rng_state(s["rng"])
    run.report["resumed_from"] = str(path)
    if run.info.main and run.state.step < run.total:
        log.info(f"resuming from {path} at step {run.state.step} of {run.total}")
