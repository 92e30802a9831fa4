"""The student trainer (``distill train``): build, restore, loop, finish.

    data (hybrid targets, augmentation) -> student -> berHu + CE + smoothness, clamped
    Kendall weights -> AdamW (encoder lr x0.1, no decay on norms/biases), warm-up + cosine
    per step, encoder frozen for the first epochs, gradient clipping -> validation, logs,
    checkpoints.

Runs in one process or under ``torchrun`` (DDP; rank 0 logs and writes checkpoints; metrics
are summed over ranks). Mixed precision is bf16 autocast on a CPU with bf16 instructions
(fp32 on one without) and fp16 with a gradient scaler on CUDA. ``resume=auto`` continues
from ``last.pt`` exactly: the sampler order is a pure function of (seed, epoch), the
augmentation of (seed, epoch, index), and the checkpoint holds every state and RNG, so an
interrupted and resumed run ends with the weights of an uninterrupted one. A NaN/inf loss
skips its step (counted, logged); too many in a row stop the run with a checkpoint of the
last good state.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import subprocess
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader
from tqdm import tqdm

from distill import __version__
from distill.config import ConfigError, to_dataclass
from distill.core.errors import DistillError
from distill.data.dataset import LoaderConfig, build_dataset
from distill.data.distributed import (
    DistInfo,
    all_agree,
    all_reduce_sum,
    barrier,
    broadcast_buffers,
    broadcast_object,
    cleanup,
    ddp_weight_difference,
    setup,
)
from distill.losses.objective import DistillObjective, LossConfig
from distill.models import checkpoint as ckpt
from distill.models.student import StudentConfig, build_student, freeze_encoder, param_groups
from distill.train.encoder_plan import EncoderPlan, encoder_plan
from distill.train.loading import (
    ResumableSampler,
    ShardSampler,
    training_data,
    val_dataset,
    worker_options,
)
from distill.train.precision import resolve_device, resolve_precision, to_device
from distill.train.resume import TrainState, restore
from distill.train.schedule import warmup_cosine
from distill.train.signals import StopSignals, TrainingInterrupted
from distill.train.step_log import StepLog
from distill.train.validation import image_grid, validate

log = logging.getLogger(__name__)


class TrainingError(DistillError, RuntimeError):
    """The run cannot go on (for example too many non-finite losses in a row)."""


@dataclass
class TrainerConfig:
    max_epochs: int = 200
    max_steps: int | None = None  # overrides max_epochs when set
    lr: float = 1e-3
    encoder_lr_mult: float = 0.1
    weight_decay: float = 1e-4
    warmup_steps: int = 0
    min_lr_ratio: float = 0.0
    freeze_encoder_epochs: int = 5
    encoder_init: str = "auto"  # auto | pretrained | random: see encoder_plan
    grad_clip: float = 1.0
    precision: str = "auto"  # auto (bf16 on CPU, fp16 on CUDA) | bf16 | fp16 | fp32
    channels_last: bool = True
    compile: bool = False
    threads: int | None = None  # torch intra-op threads (None: torch's default)
    ema: bool = False
    ema_decay: float = 0.999
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    val_every_epochs: int | None = 1
    val_every_steps: int | None = None
    log_every_steps: int = 10
    image_every_steps: int | None = 200
    ckpt_every_steps: int | None = None
    best_metric: str = "val/rmse"
    best_mode: str = "min"  # min | max
    keep_top_k: int = 3
    max_nonfinite_in_row: int = 10
    progress: bool = True


@dataclass
class Hooks:
    """Extension points for tests and callers: inspect or alter a batch, watch each step."""

    on_batch: Callable[[dict[str, Any], int], dict[str, Any]] | None = None
    on_step_end: Callable[[int, dict[str, float]], None] | None = None


class TrainModule(torch.nn.Module):
    """Student and objective in one module, so DDP also averages the Kendall gradients."""

    def __init__(self, student: torch.nn.Module, objective: DistillObjective):
        super().__init__()
        self.student, self.objective = student, objective

    def forward(self, batch: dict[str, Any]):
        out = self.student(batch["image"])
        return out, self.objective(out, batch)


# --------------------------------------------------------------------------- set-up


def _wrap(module: torch.nn.Module, info: DistInfo, device: torch.device,
          compile_model: bool) -> torch.nn.Module:
    """The callable training module: DDP under torchrun, compiled on request.

    DDP all-reduces the parameters that need gradients when it is built, so it is rebuilt
    when the encoder is frozen or unfrozen; every registered parameter is then used in
    each step and ``find_unused_parameters`` (an extra graph traversal per step) stays off.
    """
    model = module
    if info.enabled:
        model = torch.nn.parallel.DistributedDataParallel(
            module, device_ids=[device.index] if device.type == "cuda" else None)
    return torch.compile(model) if compile_model else model


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - seeds third-party users of the global RNG
    torch.manual_seed(seed)


def _code_version() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        if rev.returncode == 0:
            return f"{__version__}+{rev.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__


# --------------------------------------------------------------------------- the loop


def train(cfg: DictConfig, hooks: Hooks | None = None) -> dict[str, Any]:
    """Train a student from the composed ``train`` config; returns the final metrics."""
    hooks = hooks or Hooks()
    tc = to_dataclass(TrainerConfig, cfg.trainer, "trainer")
    if tc.best_mode not in ("min", "max"):
        raise ConfigError(f"trainer.best_mode: expected min or max, got {tc.best_mode!r}")
    device = resolve_device(tc.device)
    dtype = resolve_precision(tc.precision, device)
    if tc.precision == "auto":
        log.info("precision auto: %s on %s", {None: "fp32", torch.bfloat16: "bf16 autocast",
                                               torch.float16: "fp16 autocast"}[dtype], device)
    if tc.threads is not None:
        if tc.threads < 1:
            raise ConfigError(f"trainer.threads: expected >= 1 or null, got {tc.threads}")
        torch.set_num_threads(int(tc.threads))
    info = setup(device.type)
    if device.type == "cuda" and info.enabled:
        device = torch.device("cuda", info.local_rank)
    run_dir = Path(str(cfg.run_dir))
    ck_dir = run_dir / "checkpoints"
    try:
        with StopSignals() as stop:
            return _train(cfg, tc, device, dtype, info, run_dir, ck_dir, hooks, stop)
    finally:
        cleanup(info)


@dataclass
class TrainingRun:
    """One run's parts, made by :func:`_build`: the data and its loaders, the model, the
    objective and the optimisation, the counters, and the logs.
    :func:`~distill.train.resume.restore` loads a checkpoint into it and :func:`_loop`
    trains it."""

    cfg: DictConfig
    tc: TrainerConfig
    device: torch.device
    dtype: torch.dtype | None
    info: DistInfo
    run_dir: Path
    ck_dir: Path
    train_ds: Any
    sampler: ResumableSampler
    loader: DataLoader
    val_loader: DataLoader | None
    steps_per_epoch: int
    total: int
    student: torch.nn.Module
    objective: DistillObjective
    module: TrainModule
    plan: EncoderPlan
    optimizer: torch.optim.Optimizer
    scheduler: Any
    scaler: torch.amp.GradScaler
    ema: Any
    layout: dict[str, int]
    state: TrainState = field(default_factory=TrainState)
    report: dict[str, Any] = field(default_factory=dict)
    tb: Any = None   # the TensorBoard writer (rank 0, from _open_logs)
    images_logged: bool = False   # the validation picture of this session is written

    def save_state(self, path: Path) -> None:
        """Everything a resume needs (rank 0 writes it)."""
        if not self.info.main:
            return
        st = self.state
        ckpt.save(path, {
            "model": self.student.state_dict(), "objective": self.objective.state_dict(),
            "optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "ema": self.ema.state_dict() if self.ema is not None else None,
            "state": {**asdict(st), "top_k": [list(t) for t in st.top_k]},
            "epoch": st.step // self.steps_per_epoch, "rng": ckpt.rng_state(),
            "layout": self.layout, "config": OmegaConf.to_yaml(self.cfg, resolve=True),
            "code_version": _code_version(), "arch": str(self.cfg.model.backbone)})

    def run_validation(self) -> dict[str, Any] | None:
        """Validate once per step at most; rank 0 then keeps best.pt and the top-k."""
        tc, st = self.tc, self.state
        if self.val_loader is None or st.last_val_step == st.step:
            return None
        st.last_val_step = st.step
        evaluated = self.ema.module if self.ema is not None else self.student
        broadcast_buffers(evaluated, self.info)  # every rank validates rank 0's model
        sample: list | None = [] if self.tb is not None and not self.images_logged else None
        metrics = validate(evaluated, self.val_loader, self.device, self.dtype, self.info,
                           tc.channels_last, sample)
        if sample:   # one picture at the first validation, whatever image_every_steps says
            self.tb.add_image("val/image_grid", image_grid(*sample[0]), st.step)
            self.images_logged = True
        if tc.best_metric not in metrics:
            raise ConfigError(f"trainer.best_metric={tc.best_metric!r} is not a validation "
                              f"metric; choose from {sorted(metrics)}")
        if not self.info.main:
            return metrics
        for k, v in metrics.items():
            if isinstance(v, (int, float)):
                self.tb.add_scalar(k, v, st.step)
        score = metrics[tc.best_metric]
        if score is None:
            log.warning(f"step {st.step}: {tc.best_metric} is undefined (no valid truth in the "
                  f"validation split); best.pt not updated")
            return metrics
        if st.best is None or (score < st.best if tc.best_mode == "min" else score > st.best):
            st.best = float(score)
            self.save_state(self.ck_dir / "best.pt")
        if tc.keep_top_k > 0:
            name = f"step{st.step:08d}.pt"
            self.save_state(self.ck_dir / name)
            st.top_k = ckpt.keep_top_k(self.ck_dir, st.top_k + [(float(score), name)],
                                       tc.keep_top_k, tc.best_mode)
        return metrics


def _train(cfg, tc: TrainerConfig, device, dtype, info: DistInfo, run_dir: Path,
           ck_dir: Path, hooks: Hooks, stop: StopSignals | None = None) -> dict[str, Any]:
    run = _build(cfg, tc, device, dtype, info, run_dir, ck_dir)
    restore(run)
    done = _finished(run)
    if done is not None:
        return done
    _open_logs(run)
    running, val_metrics, bad = _loop(run, hooks, stop)
    run.report["bad_frames_skipped"] = bad
    return _finish(run, running, val_metrics)


def _finished(run: TrainingRun) -> dict[str, Any] | None:
    """A run resumed at or past its last step is finished: its results are kept (no new
    event file, metrics.json untouched) and returned, and the log says how to go on. None
    when there is training to do, or when the finished run lacks its metrics.json (killed
    while writing it): then the final weights are validated again and it is written."""
    st, metrics = run.state, run.run_dir / "metrics.json"
    if run.report["resumed_from"] is None or st.step < run.total:
        return None
    if not metrics.is_file():
        st.last_val_step = -1
        return None
    if run.info.main:
        log.info(f"{run.run_dir} is finished ({st.step} of {run.total} steps); its results "
                 f"are kept. Raise trainer.max_steps (or max_epochs) to train on, or use "
                 f"another experiment/phase for a new run")
    result = json.loads(metrics.read_text()) if run.info.main else {}
    result = broadcast_object(result, run.info)
    return {**result, "finished": True}


def _build(cfg, tc: TrainerConfig, device, dtype, info: DistInfo, run_dir: Path,
           ck_dir: Path) -> TrainingRun:
    """The data, loaders, model, objective and optimisation of a fresh run (seeded)."""
    _seed_all(int(cfg.seed))
    data_cfg = training_data(cfg, info)
    aug = OmegaConf.to_container(cfg.aug, resolve=True) if cfg.get("aug") else None
    lc = to_dataclass(LoaderConfig, data_cfg.get("loader"), "dataset.loader")
    # the knobs must work or say why they cannot (both apply to make_loader's loaders)
    if not lc.drop_last:
        raise ConfigError("dataset.loader.drop_last=false: training always drops the last "
                          "partial batch (a resumed run restarts at a whole batch of the "
                          "sampler's order)")
    if not lc.persistent_workers:
        raise ConfigError("dataset.loader.persistent_workers=false: training keeps its "
                          "spawned loader workers for the whole run (a new pool per epoch "
                          "costs seconds each and is not tested for an exact resume)")
    train_ds = build_dataset(data_cfg, aug=aug)
    val_ds = val_dataset(data_cfg, data_cfg.get("val_split"))
    sampler = ResumableSampler(train_ds, info.world_size, info.rank, True, int(cfg.seed),
                               lc.batch_size)
    steps_per_epoch = len(sampler) // lc.batch_size
    if steps_per_epoch == 0:
        raise ConfigError(f"dataset: {len(train_ds)} training frames cannot fill one batch of "
                          f"{lc.batch_size} per process; lower dataset.loader.batch_size")
    total = tc.max_steps if tc.max_steps is not None else tc.max_epochs * steps_per_epoch
    # persistent workers: the sampler's (epoch, index) keys carry the epoch to them, so the
    # augmentation stays a function of (seed, epoch, index) without a new pool per epoch
    workers = worker_options(lc.num_workers)
    persistent = bool(workers.get("num_workers"))
    loader = DataLoader(train_ds, batch_size=lc.batch_size, sampler=sampler, drop_last=True,
                        pin_memory=lc.pin_memory and device.type == "cuda",
                        persistent_workers=persistent,
                        generator=torch.Generator(), **workers)
    val_loader = None
    if val_ds is not None:
        val_loader = DataLoader(val_ds, batch_size=lc.batch_size,
                                sampler=ShardSampler(len(val_ds), info.rank, info.world_size),
                                persistent_workers=persistent,
                                generator=torch.Generator().manual_seed(int(cfg.seed)),
                                **workers)  # its own generator: no draw from the global RNG
    student = build_student(to_dataclass(StudentConfig, cfg.model, "model"))
    objective = DistillObjective(to_dataclass(LossConfig, cfg.loss, "loss"))
    module = TrainModule(student, objective).to(device)
    if tc.channels_last:
        module = module.to(memory_format=torch.channels_last)
    plan = encoder_plan(cfg, tc)
    if info.main:
        log.info("%s", plan)
    groups = param_groups(student, tc.lr, plan.lr_mult, tc.weight_decay)
    groups.append({"params": list(objective.parameters()), "lr": tc.lr, "weight_decay": 0.0,
                   "name": "kendall"})
    optimizer = torch.optim.AdamW(groups, lr=tc.lr, weight_decay=tc.weight_decay)
    ema = None
    if tc.ema:
        from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

        ema = AveragedModel(student, multi_avg_fn=get_ema_multi_avg_fn(tc.ema_decay))
    return TrainingRun(
        cfg, tc, device, dtype, info, run_dir, ck_dir, train_ds, sampler, loader, val_loader,
        steps_per_epoch, total, student, objective, module, plan, optimizer,
        warmup_cosine(optimizer, total, tc.warmup_steps, tc.min_lr_ratio),
        torch.amp.GradScaler(device.type, enabled=dtype == torch.float16), ema,
        {"steps_per_epoch": steps_per_epoch, "world_size": info.world_size,
         "batch_size": lc.batch_size},
        report={"resumed_from": None, "init_from": None, "encoder": asdict(plan)})


def _open_logs(run: TrainingRun) -> None:
    """Rank 0: the run folder, its config.yaml and the TensorBoard writer."""
    if not run.info.main:
        return
    run.run_dir.mkdir(parents=True, exist_ok=True)
    for stale in run.ck_dir.glob(".*.tmp.*"):  # left by a process killed mid-write
        stale.unlink(missing_ok=True)
    (run.run_dir / "config.yaml").write_text(OmegaConf.to_yaml(run.cfg, resolve=True))
    from torch.utils.tensorboard import SummaryWriter

    run.tb = SummaryWriter(str(run.run_dir / "tb"))
    bs = run.layout["batch_size"]
    log.info(f"train: {len(run.train_ds)} frames, {run.steps_per_epoch} steps per epoch of "
             f"{bs} x {run.info.world_size} process(es), steps {run.state.step} -> {run.total}; "
             f"run folder {run.run_dir} (tensorboard --logdir {run.run_dir / 'tb'})")


def _optimise(run: TrainingRun, forward: Any, b: dict[str, Any]) -> tuple[Any, Any, float]:
    """One optimizer step on batch ``b``; a non-finite loss or gradient skips it (every rank
    together) and restores the norm statistics. Returns (outputs, loss, gradient norm)."""
    student, optimizer, scaler, state = run.student, run.optimizer, run.scaler, run.state
    buffers = [t.detach().clone() for t in student.buffers()]
    with torch.autocast(run.device.type, dtype=run.dtype or torch.float32,
                        enabled=run.dtype is not None):
        out, loss = forward(b)
    optimizer.zero_grad(set_to_none=True)
    grad_norm = float("nan")
    ok = all_agree(torch.isfinite(loss.total.detach()), run.info)
    if ok:
        scaler.scale(loss.total).backward()
        scaler.unscale_(optimizer)
        grad_norm = float(torch.nn.utils.clip_grad_norm_(run.module.parameters(),
                                                         run.tc.grad_clip))
        # with the scaler on, it skips non-finite gradients itself; without it, we do
        # (DDP all-reduced the gradients, so every rank sees the same norm)
        ok = scaler.is_enabled() or math.isfinite(grad_norm)
    if ok:
        scaler.step(optimizer)
        scaler.update()
        run.objective.project_()
        if run.ema is not None:
            run.ema.update_parameters(student)
        state.nonfinite_in_row = 0
    else:
        optimizer.zero_grad(set_to_none=True)
        for t, saved in zip(student.buffers(), buffers, strict=True):
            t.copy_(saved)  # the bad forward must not leave NaN in the norm statistics
        state.skipped_nonfinite += 1
        state.nonfinite_in_row += 1
        if run.tb is not None:
            run.tb.add_scalar("train/nonfinite_skipped", state.skipped_nonfinite, state.step)
    run.scheduler.step()
    state.step += 1
    if state.nonfinite_in_row >= run.tc.max_nonfinite_in_row:
        run.save_state(run.ck_dir / "last.pt")
        raise TrainingError(
            f"{state.nonfinite_in_row} non-finite losses or gradients in a row at step "
            f"{state.step} ({state.skipped_nonfinite} skipped in all); the last good state is "
            f"in {run.ck_dir / 'last.pt'} - check the data and lower trainer.lr")
    return out, loss, grad_norm


ETA_AFTER_STEPS = 10   # the log states the estimated time once this many steps are timed


def _loop(run: TrainingRun, hooks: Hooks, stop: StopSignals | None = None
          ) -> tuple[dict[str, float], dict[str, Any] | None, int]:
    """Train from ``run.state.step`` to ``run.total``: epochs of the resumable sampler,
    the encoder frozen for the plan's first epochs, validation and checkpoints on their
    schedules; a stop signal ends it at a step boundary with ``last.pt`` saved. Returns the
    running loss terms, the last validation metrics and the bad frames skipped (this
    session, all ranks)."""
    tc, state, spe = run.tc, run.state, run.steps_per_epoch
    run.module.train()
    bar = tqdm(total=run.total, initial=state.step, desc="train", unit="step",
               disable=not (tc.progress and run.info.main))
    step_log = StepLog(run)
    val_metrics: dict[str, Any] | None = None
    wrapped_frozen: bool | None = None  # the encoder state the DDP wrapper was built for
    forward: Any = None
    first, t0 = state.step, None
    while state.step < run.total:
        epoch, start = divmod(state.step, spe)
        run.sampler.set_epoch(epoch)
        run.sampler.set_start(start)
        run.train_ds.set_epoch(epoch)
        # the loader's own generator (worker seeds), reseeded per epoch: a resumed run makes
        # the same draws as an uninterrupted one, and the global RNG is left to the model
        run.loader.generator.manual_seed(int(run.cfg.seed) * 1_000_003 + epoch)
        frozen = epoch < run.plan.freeze_epochs
        freeze_encoder(run.student, frozen)
        if frozen != wrapped_frozen:  # DDP registers the parameters that need gradients
            forward = _wrap(run.module, run.info, run.device, tc.compile)
            wrapped_frozen = frozen
        for batch in run.loader:
            if hooks.on_batch is not None:
                batch = hooks.on_batch(batch, state.step)
            out, loss, grad_norm = _optimise(run, forward, to_device(batch, run.device,
                                                               tc.channels_last))
            terms = step_log(bar, batch, out, loss, grad_norm)
            if hooks.on_step_end is not None:
                hooks.on_step_end(state.step, terms)
            # validation before any checkpoint of this step, so a resume never loses one
            epoch_done = state.step % spe == 0
            if (epoch_done and tc.val_every_epochs
                    and (state.step // spe) % tc.val_every_epochs == 0) or (
                    tc.val_every_steps and state.step % tc.val_every_steps == 0):
                val_metrics = run.run_validation() or val_metrics
            if epoch_done or (tc.ckpt_every_steps and state.step % tc.ckpt_every_steps == 0):
                run.save_state(run.ck_dir / "last.pt")
            if state.step == first + 1:
                t0 = time.perf_counter()   # the first step (set-up, warm-up) is not timed
            elif t0 is not None and state.step == first + 1 + ETA_AFTER_STEPS \
                    and run.info.main and state.step < run.total:
                per = (time.perf_counter() - t0) / ETA_AFTER_STEPS
                log.info(f"{per:.2f} s per step: about {_duration(per * (run.total - state.step))}"
                         f" for the {run.total - state.step} steps left (validation aside)")
            if stop is not None and not all_agree(
                    torch.tensor(stop.received is None, device=run.device), run.info):
                _interrupt(run, stop, bar)
            if state.step >= run.total:
                break
    bar.close()
    if tc.val_every_epochs or tc.val_every_steps:  # the final weights are always validated
        val_metrics = run.run_validation() or val_metrics
    bad = int(all_reduce_sum(np.array([step_log.bad_frames], np.float64), run.info)[0])
    if bad and run.info.main:
        log.warning(f"{bad} training items replaced a bad frame (dataset.on_error=skip); "
                    f"dataset.on_error=raise names the first one")
    return step_log.running, val_metrics, bad


def _duration(seconds: float) -> str:
    """3 h 05 min, 12 min, 40 s."""
    m = int(round(seconds / 60))
    if seconds < 60:
        return f"{seconds:.0f} s"
    return f"{m // 60} h {m % 60:02d} min" if m >= 60 else f"{m} min"


def _interrupt(run: TrainingRun, stop: StopSignals, bar: Any) -> None:
    """Save last.pt, close the logs and raise :class:`TrainingInterrupted`."""
    import signal

    bar.close()
    run.save_state(run.ck_dir / "last.pt")
    if run.tb is not None:
        run.tb.close()
    signum = stop.received or signal.SIGINT
    name = signal.Signals(signum).name
    raise TrainingInterrupted(
        f"{name}: stopped at step {run.state.step} of {run.total} and saved "
        f"{run.ck_dir / 'last.pt'}; run the same command again to resume from it "
        f"(resume=auto)", 128 + int(signum))


def _finish(run: TrainingRun, running: dict[str, float],
            val_metrics: dict[str, Any] | None) -> dict[str, Any]:
    """The last checkpoint, the DDP weight check and metrics.json."""
    run.save_state(run.ck_dir / "last.pt")
    barrier(run.info)
    st = run.state
    result = {"steps": st.step, "skipped_nonfinite": st.skipped_nonfinite,
              "world_size": run.info.world_size,
              "ddp_max_weight_difference": ddp_weight_difference(run.student, run.info),
              "best": st.best, "best_metric": run.tc.best_metric,
              "train": running, "val": val_metrics, "top_k": st.top_k, **run.report}
    if run.info.main:
        (run.run_dir / "metrics.json").write_text(json.dumps(result, indent=2, default=str))
        run.tb.close()
    return result


def run(cfg: DictConfig) -> int:
    result = train(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        val = result.get("val") or {}

        def num(key: str) -> str:
            v = val.get(key)
            return "-" if v is None else f"{v:.4g}"

        print(f"trained {result['steps']} steps ({result['skipped_nonfinite']} non-finite "
              f"skipped, {result.get('bad_frames_skipped', 0)} bad frames replaced); "
              f"val rmse {num('val/rmse')} m, abs_rel {num('val/abs_rel')}, "
              f"miou {num('val/miou')}; run folder {cfg.run_dir}")
    return 0
