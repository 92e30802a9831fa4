"""The student trainer (``distill train``): one loop, top to bottom.

    data (hybrid targets, augmentation) -> student -> berHu + CE + smoothness, clamped
    Kendall weights -> AdamW (encoder lr x0.1, no decay on norms/biases), warm-up + cosine
    per step, encoder frozen for the first epochs, gradient clipping -> validation, logs,
    checkpoints.

Runs in one process or under ``torchrun`` (DDP; rank 0 logs and writes checkpoints; metrics
are summed over ranks). Mixed precision is bf16 autocast on the CPU and fp16 with a gradient
scaler on CUDA. ``resume=auto`` continues from ``last.pt`` exactly: the sampler order is a
pure function of (seed, epoch), the augmentation of (seed, epoch, index), and the checkpoint
holds every state and RNG, so an interrupted and resumed run ends with the weights of an
uninterrupted one. A NaN/inf loss skips its step (counted, logged); too many in a row stop
the run with a checkpoint of the last good state.
"""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader, DistributedSampler, Sampler
from tqdm import tqdm

from distill import __version__
from distill.config import ConfigError, to_dataclass
from distill.core.metrics import DepthMetrics, SegMetrics
from distill.data.dataset import FrameDataset, LoaderConfig, MixedDataset, build_dataset
from distill.losses.objective import DistillObjective, LossConfig
from distill.models import checkpoint as ckpt
from distill.models.student import StudentConfig, build_student, freeze_encoder, param_groups
from distill.train.distributed import DistInfo, all_reduce_sum, barrier, cleanup, setup
from distill.train.schedule import warmup_cosine


class TrainingError(RuntimeError):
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
class TrainState:
    """Counters saved in every checkpoint."""

    step: int = 0  # batches consumed (optimizer steps + skipped non-finite steps)
    skipped_nonfinite: int = 0
    nonfinite_in_row: int = 0
    best: float | None = None
    top_k: list[tuple[float, str]] = field(default_factory=list)
    last_val_step: int = -1  # validation runs at most once per step (also across a resume)


@dataclass
class Hooks:
    """Extension points for tests and callers: inspect or alter a batch, watch each step."""

    on_batch: Callable[[dict[str, Any], int], dict[str, Any]] | None = None
    on_step_end: Callable[[int, dict[str, float]], None] | None = None


class ResumableSampler(DistributedSampler):
    """A DistributedSampler that can start part-way into an epoch (``set_start``), so a
    resumed run sees exactly the batches an uninterrupted one would have."""

    def __init__(self, dataset, num_replicas: int, rank: int, shuffle: bool, seed: int,
                 batch_size: int):
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle,
                         seed=seed, drop_last=True)
        self.batch_size = batch_size
        self.start_batch = 0

    def set_start(self, batch_index: int) -> None:
        self.start_batch = int(batch_index)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        """(epoch, index) keys: the dataset draws the epoch's augmentation from them, so
        persistent workers need no fresh copy of the dataset per epoch."""
        idx = list(super().__iter__())
        return iter([(self.epoch, i) for i in idx[self.start_batch * self.batch_size:]])

    def __len__(self) -> int:
        return max(0, self.num_samples - self.start_batch * self.batch_size)


class ShardSampler(Sampler):
    """Validation order: every rank takes every ``world``-th item, nothing repeated."""

    def __init__(self, n: int, rank: int, world: int):
        self.idx = list(range(rank, n, world))

    def __iter__(self) -> Iterator[int]:
        return iter(self.idx)

    def __len__(self) -> int:
        return len(self.idx)


class TrainModule(torch.nn.Module):
    """Student and objective in one module, so DDP also averages the Kendall gradients."""

    def __init__(self, student: torch.nn.Module, objective: DistillObjective):
        super().__init__()
        self.student, self.objective = student, objective

    def forward(self, batch: dict[str, Any]):
        out = self.student(batch["image"])
        return out, self.objective(out, batch)


# --------------------------------------------------------------------------- set-up


LOADER_TIMEOUT_S = 600  # a worker that delivers nothing for this long is an error, not a hang


def _worker_options(num_workers: int) -> dict[str, Any]:
    """DataLoader worker settings. Workers are spawned: forking the training process (which
    runs thread pools: OpenMP, TensorBoard's writer) can deadlock a child on a lock held by
    another thread at fork time, and a fork server's children outlive a killed trainer.
    Spawned workers are the trainer's own children and exit with it."""
    if num_workers <= 0:
        return {"num_workers": 0}
    return {"num_workers": num_workers, "multiprocessing_context": "spawn",
            "worker_init_fn": _quiet_worker, "timeout": LOADER_TIMEOUT_S}


def _quiet_worker(_worker_id: int) -> None:
    """Loader workers use one OpenCV thread (torch already gives them one): on a small
    machine their thread pools would otherwise compete with the training step's."""
    import cv2

    cv2.setNumThreads(1)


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


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"trainer.device={name}: CUDA is not available on this machine")
    return dev


def _precision(name: str, device: torch.device) -> torch.dtype | None:
    if name == "auto":
        return torch.bfloat16 if device.type == "cpu" else torch.float16
    table = {"bf16": torch.bfloat16, "fp16": torch.float16, "fp32": None}
    if name not in table:
        raise ConfigError(f"trainer.precision: expected auto, bf16, fp16 or fp32, got {name!r}")
    if name == "fp16" and device.type == "cpu":
        raise ConfigError("trainer.precision=fp16 needs CUDA; use bf16 on the CPU")
    return table[name]


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - seeds third-party users of the global RNG
    torch.manual_seed(seed)


def _to(batch: dict[str, Any], device: torch.device, channels_last: bool) -> dict[str, Any]:
    out = {}
    for k, v in batch.items():
        if torch.is_tensor(v):
            v = v.to(device, non_blocking=True)
            if k == "image" and channels_last:
                v = v.contiguous(memory_format=torch.channels_last)
        out[k] = v
    return out


def _code_version() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        if rev.returncode == 0:
            return f"{__version__}+{rev.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__


@dataclass
class EncoderPlan:
    """How the encoder is trained: frozen epochs and its lr multiplier, and why."""

    init: str            # pretrained | random
    source: str | None   # where its weights come from (model.pretrained / init_from)
    freeze_epochs: int
    lr_mult: float

    def __str__(self) -> str:
        if self.init == "random":
            return (f"encoder: random init -> trained from step 0 at lr x{self.lr_mult:g} "
                    f"(freezing and trainer.encoder_lr_mult apply to an encoder with weights: "
                    f"model.pretrained, init_from, or trainer.encoder_init=pretrained)")
        return (f"encoder: weights from {self.source} -> frozen for {self.freeze_epochs} "
                f"epoch(s), then lr x{self.lr_mult:g}")


def encoder_plan(cfg: DictConfig, tc: TrainerConfig) -> EncoderPlan:
    """The paper freezes a *pretrained* encoder for its first epochs so the new decoders can
    settle, and trains it at 0.1x the decoder lr. A randomly initialised encoder gains
    nothing from either: it is trained from the first step at the decoders' lr.

    ``trainer.encoder_init``: ``auto`` decides from ``model.pretrained`` and ``init_from``
    (weights from somewhere -> pretrained); ``pretrained`` / ``random`` force the rule."""
    if tc.encoder_init not in ("auto", "pretrained", "random"):
        raise ConfigError(f"trainer.encoder_init: expected auto, pretrained or random, got "
                          f"{tc.encoder_init!r}")
    source = None
    if cfg.model.get("pretrained"):
        source = f"model.pretrained={cfg.model.pretrained}"
    elif cfg.get("init_from"):
        source = f"init_from={cfg.init_from}"
    pretrained = source is not None if tc.encoder_init == "auto" else \
        tc.encoder_init == "pretrained"
    if not pretrained:
        return EncoderPlan("random", source, 0, 1.0)
    return EncoderPlan("pretrained", source or "trainer.encoder_init=pretrained",
                       int(tc.freeze_encoder_epochs), float(tc.encoder_lr_mult))


def resolve_init(init_from: str, cfg: DictConfig) -> Path:
    """``init_from`` is a checkpoint file, or a phase name of this experiment."""
    p = Path(init_from)
    if p.suffix == ".pt" or p.exists():
        return p
    run_dir = Path(cfg.runs_root) / str(cfg.experiment) / init_from
    found = ckpt.phase_checkpoint(run_dir)
    if found is None:
        raise ckpt.CheckpointError(f"init_from={init_from}: neither a checkpoint file nor a "
                                   f"finished phase ({run_dir / 'checkpoints'} has no best.pt "
                                   f"or last.pt)")
    return found


# --------------------------------------------------------------------------- validation


@torch.no_grad()
def validate(model: torch.nn.Module, loader: DataLoader, device: torch.device,
             dtype: torch.dtype | None, info: DistInfo, channels_last: bool) -> dict[str, Any]:
    """Depth metrics against truth (or the hybrid target where a store has no truth) and
    mIoU, summed over ranks."""
    was_training = model.training
    model.eval()
    depth, seg = DepthMetrics(), SegMetrics()
    for batch in loader:
        b = _to(batch, device, channels_last)
        with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
            out = model(b["image"])
        pred = out.depth.float()
        has_gt = b["has_gt"].view(-1, 1, 1, 1).bool()
        ref = torch.where(has_gt, b["gt"], b["target"] * b["target_mask"])
        depth.update(pred, ref)
        seg.update(out.seg_logits.float(), b["seg"])
    depth.load_state(all_reduce_sum(depth.state(), info))
    seg.load_state(all_reduce_sum(seg.state(), info))
    model.train(was_training)
    d, s = depth.compute(), seg.compute()
    out = {f"val/{k}": v for k, v in d.items()}
    out["val/miou"] = s["miou"]
    out.update({f"val/iou/{k}": v for k, v in s["iou"].items()})
    return out


def image_grid(batch: dict[str, Any], out, n: int = 4) -> np.ndarray:
    """(3, H, 4W * rows) uint8: RGB | target (ToF blue-ish, teacher by colour map) | prediction
    | segmentation, for the first ``n`` images."""
    from distill.data.colorize import colorize_depth, colorize_labels, colorize_source
    from distill.data.dataset import denormalize_image

    rows = []
    for i in range(min(n, batch["image"].shape[0])):
        rgb = denormalize_image(batch["image"][i])
        tgt = colorize_depth(batch["target"][i, 0].cpu().numpy())
        src = colorize_source(batch["source"][i, 0].cpu().numpy())
        target = (0.7 * tgt + 0.3 * src).astype(np.uint8)
        pred = colorize_depth(out.depth[i, 0].detach().float().cpu().numpy())
        seg = colorize_labels(out.seg_logits[i].argmax(0).cpu().numpy().astype(np.uint8))
        rows.append(np.concatenate([rgb, target, pred, seg], 1))
    return np.concatenate(rows, 0).transpose(2, 0, 1)


# --------------------------------------------------------------------------- the loop


def train(cfg: DictConfig, hooks: Hooks | None = None) -> dict[str, Any]:
    """Train a student from the composed ``train`` config; returns the final metrics."""
    hooks = hooks or Hooks()
    tc = to_dataclass(TrainerConfig, cfg.trainer, "trainer")
    if tc.best_mode not in ("min", "max"):
        raise ConfigError(f"trainer.best_mode: expected min or max, got {tc.best_mode!r}")
    device = _device(tc.device)
    dtype = _precision(tc.precision, device)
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
        return _train(cfg, tc, device, dtype, info, run_dir, ck_dir, hooks)
    finally:
        cleanup(info)


def _train(cfg, tc: TrainerConfig, device, dtype, info: DistInfo, run_dir: Path,
           ck_dir: Path, hooks: Hooks) -> dict[str, Any]:
    _seed_all(int(cfg.seed))
    # ---- data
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
    val_split = data_cfg.get("val_split")
    val_ds = _maybe_val(data_cfg, val_split)
    sampler = ResumableSampler(train_ds, info.world_size, info.rank, True, int(cfg.seed),
                               lc.batch_size)
    steps_per_epoch = len(sampler) // lc.batch_size
    if steps_per_epoch == 0:
        raise ConfigError(f"dataset: {len(train_ds)} training frames cannot fill one batch of "
                          f"{lc.batch_size} per process; lower dataset.loader.batch_size")
    total = tc.max_steps if tc.max_steps is not None else tc.max_epochs * steps_per_epoch
    # persistent workers: the sampler's (epoch, index) keys carry the epoch to them, so the
    # augmentation stays a function of (seed, epoch, index) without a new pool per epoch
    workers = _worker_options(lc.num_workers)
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
    # ---- model, objective, optimisation
    student = build_student(to_dataclass(StudentConfig, cfg.model, "model"))
    objective = DistillObjective(to_dataclass(LossConfig, cfg.loss, "loss"))
    module = TrainModule(student, objective).to(device)
    if tc.channels_last:
        module = module.to(memory_format=torch.channels_last)
    plan = encoder_plan(cfg, tc)
    if info.main:
        print(plan)
    groups = param_groups(student, tc.lr, plan.lr_mult, tc.weight_decay)
    groups.append({"params": list(objective.parameters()), "lr": tc.lr, "weight_decay": 0.0,
                   "name": "kendall"})
    optimizer = torch.optim.AdamW(groups, lr=tc.lr, weight_decay=tc.weight_decay)
    scheduler = warmup_cosine(optimizer, total, tc.warmup_steps, tc.min_lr_ratio)
    scaler = torch.amp.GradScaler(device.type, enabled=dtype == torch.float16)
    ema = None
    if tc.ema:
        from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

        ema = AveragedModel(student, multi_avg_fn=get_ema_multi_avg_fn(tc.ema_decay))
    state = TrainState()
    layout = {"steps_per_epoch": steps_per_epoch, "world_size": info.world_size,
              "batch_size": lc.batch_size}
    # ---- resume or initialise (rank 0 decides, so all ranks agree without a shared disk)
    resume = str(cfg.get("resume", "auto"))
    last = ck_dir / "last.pt"
    resume_path = None
    if resume == "auto":
        resume_path = last if last.is_file() else None
    elif resume in ("never", "none", ""):
        if info.main and any(ck_dir.glob("*.pt")):
            raise ConfigError(f"resume={resume}: {ck_dir} holds checkpoints of an earlier run; "
                              f"use resume=auto, or another experiment/phase (or delete them)")
    else:
        resume_path = Path(resume)
    resume_path = _broadcast_object(resume_path, info)
    report: dict[str, Any] = {"resumed_from": None, "init_from": None,
                              "encoder": asdict(plan)}
    if resume_path is not None:
        s = ckpt.load(resume_path)
        saved = s.get("layout", {})
        if saved and saved != layout:
            raise ConfigError(f"{resume_path}: saved with {saved}, this run has {layout}; a "
                              f"resume must keep the batch size, process count and data set "
                              f"(use init_from= to start a new run from these weights)")
        missing, unexpected = ckpt.load_weights(student, s, resume_path)
        if missing or unexpected:
            raise ckpt.CheckpointError(f"{resume_path}: does not match this model exactly "
                                       f"(missing {missing[:3]}, unexpected {unexpected[:3]})")
        objective.load_state_dict(s["objective"])
        optimizer.load_state_dict(s["optimizer"])
        scheduler.load_state_dict(s["scheduler"])
        if s["scaler"]:  # an empty state: saved with the scaler off (CPU, bf16, fp32)
            scaler.load_state_dict(s["scaler"])
        if ema is not None and s.get("ema") is not None:
            ema.load_state_dict(s["ema"])
        st = s["state"]
        state = TrainState(int(st["step"]), int(st["skipped_nonfinite"]),
                           int(st["nonfinite_in_row"]), st["best"],
                           [(float(a), str(b)) for a, b in st["top_k"]],
                           int(st.get("last_val_step", -1)))
        ckpt.set_rng_state(s["rng"])
        report["resumed_from"] = str(resume_path)
    elif cfg.get("init_from"):
        path = resolve_init(str(cfg.init_from), cfg)
        missing, unexpected = ckpt.load_weights(student, ckpt.load(path), path)
        report["init_from"] = {"path": str(path), "missing": missing, "unexpected": unexpected}
        if info.main:
            print(f"init_from {path}: {len(missing)} missing, {len(unexpected)} unexpected keys"
                  + (f" (missing: {missing[:5]})" if missing else ""))
    wrapped_frozen: bool | None = None  # the encoder state the DDP wrapper was built for
    forward: Any = None
    # ---- logging
    tb = None
    if info.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        for stale in ck_dir.glob(".*.tmp.*"):  # left by a process killed mid-write
            stale.unlink(missing_ok=True)
        (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        from torch.utils.tensorboard import SummaryWriter

        tb = SummaryWriter(str(run_dir / "tb"))

    def save_state(path: Path) -> None:
        if not info.main:
            return
        ckpt.save(path, {
            "model": student.state_dict(), "objective": objective.state_dict(),
            "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
            "scaler": scaler.state_dict(), "ema": ema.state_dict() if ema is not None else None,
            "state": {**asdict(state), "top_k": [list(t) for t in state.top_k]},
            "epoch": state.step // steps_per_epoch, "rng": ckpt.rng_state(), "layout": layout,
            "config": OmegaConf.to_yaml(cfg, resolve=True), "code_version": _code_version(),
            "arch": str(cfg.model.backbone)})

    def run_validation() -> dict[str, Any] | None:
        """Validate once per step at most; rank 0 then keeps best.pt and the top-k."""
        if val_loader is None or state.last_val_step == state.step:
            return None
        state.last_val_step = state.step
        evaluated = ema.module if ema is not None else student
        _broadcast_buffers(evaluated, info)  # every rank validates rank 0's model
        metrics = validate(evaluated, val_loader, device, dtype, info, tc.channels_last)
        if tc.best_metric not in metrics:
            raise ConfigError(f"trainer.best_metric={tc.best_metric!r} is not a validation "
                              f"metric; choose from {sorted(metrics)}")
        if info.main:
            for k, v in metrics.items():
                if isinstance(v, (int, float)):
                    tb.add_scalar(k, v, state.step)
            score = metrics[tc.best_metric]
            if score is None:
                print(f"step {state.step}: {tc.best_metric} is undefined (no valid truth in the "
                      f"validation split); best.pt not updated")
            else:
                better = state.best is None or (score < state.best if tc.best_mode == "min"
                                                else score > state.best)
                if better:
                    state.best = float(score)
                    save_state(ck_dir / "best.pt")
                if tc.keep_top_k > 0:
                    name = f"step{state.step:08d}.pt"
                    save_state(ck_dir / name)
                    state.top_k = ckpt.keep_top_k(ck_dir, state.top_k + [(float(score), name)],
                                                  tc.keep_top_k, tc.best_mode)
        return metrics

    # ---- loop
    module.train()
    bar = tqdm(total=total, initial=state.step, desc="train", unit="step",
               disable=not (tc.progress and info.main))
    val_metrics: dict[str, Any] | None = None
    running: dict[str, float] = {}
    t_last, n_last = time.perf_counter(), 0
    while state.step < total:
        epoch, start = divmod(state.step, steps_per_epoch)
        sampler.set_epoch(epoch)
        sampler.set_start(start)
        train_ds.set_epoch(epoch)
        # the loader's own generator (worker seeds), reseeded per epoch: a resumed run makes
        # the same draws as an uninterrupted one, and the global RNG is left to the model
        loader.generator.manual_seed(int(cfg.seed) * 1_000_003 + epoch)
        frozen = epoch < plan.freeze_epochs
        freeze_encoder(student, frozen)
        if frozen != wrapped_frozen:  # DDP registers the parameters that need gradients
            forward = _wrap(module, info, device, tc.compile)
            wrapped_frozen = frozen
        for batch in loader:
            if hooks.on_batch is not None:
                batch = hooks.on_batch(batch, state.step)
            b = _to(batch, device, tc.channels_last)
            buffers = [t.detach().clone() for t in student.buffers()]
            with torch.autocast(device.type, dtype=dtype or torch.float32,
                                enabled=dtype is not None):
                out, loss = forward(b)
            optimizer.zero_grad(set_to_none=True)
            grad_norm = float("nan")
            ok = _all_agree(torch.isfinite(loss.total.detach()), info)
            if ok:
                scaler.scale(loss.total).backward()
                scaler.unscale_(optimizer)
                grad_norm = float(torch.nn.utils.clip_grad_norm_(module.parameters(),
                                                                 tc.grad_clip))
                # with the scaler on, it skips non-finite gradients itself; without it, we do
                # (DDP all-reduced the gradients, so every rank sees the same norm)
                ok = scaler.is_enabled() or math.isfinite(grad_norm)
            if ok:
                scaler.step(optimizer)
                scaler.update()
                objective.project_()
                if ema is not None:
                    ema.update_parameters(student)
                state.nonfinite_in_row = 0
            else:
                optimizer.zero_grad(set_to_none=True)
                for t, saved in zip(student.buffers(), buffers, strict=True):
                    t.copy_(saved)  # the bad forward must not leave NaN in the norm statistics
                state.skipped_nonfinite += 1
                state.nonfinite_in_row += 1
                if tb is not None:
                    tb.add_scalar("train/nonfinite_skipped", state.skipped_nonfinite, state.step)
            scheduler.step()
            state.step += 1
            if state.nonfinite_in_row >= tc.max_nonfinite_in_row:
                save_state(ck_dir / "last.pt")
                raise TrainingError(
                    f"{state.nonfinite_in_row} non-finite losses or gradients in a row at step "
                    f"{state.step} ({state.skipped_nonfinite} skipped in all); the last good "
                    f"state is in {ck_dir / 'last.pt'} - check the data and lower trainer.lr")
            n_last += b["image"].shape[0] * info.world_size
            terms = loss.scalars()
            log_now = state.step % tc.log_every_steps == 0 or state.step == 1
            if info.enabled and log_now:
                terms = _mean_over_ranks(terms, info)
            for k, v in terms.items():
                if math.isfinite(v):
                    running[k] = v if k not in running else 0.9 * running[k] + 0.1 * v
            bar.update(1)
            bar.set_postfix({k: f"{running[k]:.3f}" for k in ("total", "berhu", "ce")
                             if k in running})
            if tb is not None:  # the Kendall weights every step (the issue asks for it)
                for k in ("kendall_depth_weight", "kendall_seg_weight", "log_var_depth",
                          "log_var_seg"):
                    if k in terms:
                        tb.add_scalar(f"train/{k}", terms[k], state.step)
            if tb is not None and log_now:
                now = time.perf_counter()
                for k, v in terms.items():
                    if not k.startswith(("kendall_", "log_var_")):
                        tb.add_scalar(f"train/{k}", v, state.step)
                for g in optimizer.param_groups:
                    tb.add_scalar(f"train/lr/{g.get('name', 'group')}", g["lr"], state.step)
                tb.add_scalar("train/grad_norm", grad_norm, state.step)
                tb.add_scalar("train/samples_per_s", n_last / max(now - t_last, 1e-9),
                              state.step)
                t_last, n_last = now, 0
            if tb is not None and tc.image_every_steps and state.step % tc.image_every_steps == 0:
                tb.add_image("train/images", image_grid(batch, out), state.step)
            if hooks.on_step_end is not None:
                hooks.on_step_end(state.step, terms)
            # validation before any checkpoint of this step, so a resume never loses one
            epoch_done = state.step % steps_per_epoch == 0
            if (epoch_done and tc.val_every_epochs
                    and (state.step // steps_per_epoch) % tc.val_every_epochs == 0) or (
                    tc.val_every_steps and state.step % tc.val_every_steps == 0):
                val_metrics = run_validation() or val_metrics
            if epoch_done or (tc.ckpt_every_steps and state.step % tc.ckpt_every_steps == 0):
                save_state(ck_dir / "last.pt")
            if state.step >= total:
                break
    bar.close()
    if tc.val_every_epochs or tc.val_every_steps:  # the final weights are always validated
        val_metrics = run_validation() or val_metrics
    save_state(ck_dir / "last.pt")
    barrier(info)
    ddp_diff = _ddp_weight_difference(student, info)
    result = {"steps": state.step, "skipped_nonfinite": state.skipped_nonfinite,
              "world_size": info.world_size, "ddp_max_weight_difference": ddp_diff,
              "best": state.best, "best_metric": tc.best_metric,
              "train": running, "val": val_metrics, "top_k": state.top_k, **report}
    if info.main:
        (run_dir / "metrics.json").write_text(json.dumps(result, indent=2, default=str))
        tb.close()
    return result


def _broadcast_object(obj: Any, info: DistInfo) -> Any:
    if not info.enabled:
        return obj
    box = [obj]
    torch.distributed.broadcast_object_list(box, src=0)
    return box[0]


def _broadcast_buffers(model: torch.nn.Module, info: DistInfo) -> None:
    """Norm statistics drift apart across ranks (each updates them with its own batches)."""
    if info.enabled:
        for t in model.buffers():
            torch.distributed.broadcast(t, src=0)


def _all_agree(flag: torch.Tensor, info: DistInfo) -> bool:
    """True when the flag holds on every rank (all must skip together, or DDP deadlocks)."""
    f = flag.to(torch.float32).reshape(1)
    if info.enabled:
        torch.distributed.all_reduce(f, op=torch.distributed.ReduceOp.MIN)
    return bool(f.item() > 0)


def _mean_over_ranks(terms: dict[str, float], info: DistInfo) -> dict[str, float]:
    keys = sorted(terms)
    v = torch.tensor([terms[k] for k in keys], dtype=torch.float64)
    torch.distributed.all_reduce(v, op=torch.distributed.ReduceOp.SUM)
    return {k: float(x) / info.world_size for k, x in zip(keys, v.tolist(), strict=True)}


def _ddp_weight_difference(model: torch.nn.Module, info: DistInfo) -> float | None:
    """Largest difference of any weight from rank 0's, over all ranks (0.0 when DDP kept
    them in step; None without DDP). Cheap, once per run."""
    if not info.enabled:
        return None
    flat = torch.cat([p.detach().float().reshape(-1) for p in model.parameters()])
    ref = flat.clone()
    torch.distributed.broadcast(ref, src=0)
    diff = (flat - ref).abs().max()
    torch.distributed.all_reduce(diff, op=torch.distributed.ReduceOp.MAX)
    return float(diff)


def training_data(cfg: DictConfig, info: DistInfo) -> dict[str, Any]:
    """The ``dataset`` section with its data: ``data=``, ``dataset.path``/``mix``, or else
    the stores of ``train_roles`` (synthetic ones rendered on first use, by rank 0)."""
    if OmegaConf.select(cfg, "recipe.phases") is not None:
        raise ConfigError("recipe=ablation is the ablation graph, not a recipe: run "
                          "`distill ablate` (or pick a phase, e.g. recipe=v5)")
    data_cfg = OmegaConf.to_container(cfg.dataset, resolve=True)
    if cfg.get("data"):
        data_cfg["path"] = str(cfg.data)
    if data_cfg.get("path") or data_cfg.get("mix") or not cfg.get("train_roles"):
        return data_cfg
    from distill.data.roles import roles_dataset

    roles = list(cfg.train_roles)
    if info.main:
        print(f"data: roles {roles} (roles.<name>.path=... points a role at a frame store)")
        roles_dataset(cfg, roles, render=True, progress=bool(cfg.trainer.progress))
    barrier(info)
    data_cfg.update(roles_dataset(cfg, roles, render=False))
    return data_cfg


def _maybe_val(data_cfg: dict[str, Any], val_split: str | None
               ) -> FrameDataset | MixedDataset | None:
    """The validation set, or None (said once) when the store(s) have no such split."""
    if not val_split:
        return None
    paths = [data_cfg.get("path")] if not data_cfg.get("mix") else [
        m.get("path") for m in data_cfg["mix"]]
    from distill.data.framestore import FrameStore

    missing = [p for p in paths if p and val_split not in FrameStore(p).meta.splits]
    if missing:
        print(f"no validation: split {val_split!r} is not in {missing} (dataset.val_split)")
        return None
    return build_dataset({**data_cfg, "split": val_split}, aug=None)


def run(cfg: DictConfig) -> int:
    result = train(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        val = result.get("val") or {}
        print(f"trained {result['steps']} steps ({result['skipped_nonfinite']} skipped); "
              f"val rmse {val.get('val/rmse')}, abs_rel {val.get('val/abs_rel')}, "
              f"miou {val.get('val/miou')}; run folder {cfg.run_dir}")
    return 0
