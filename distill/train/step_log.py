"""The trainer's per-step log: the running loss terms, the progress bar's postfix and the
TensorBoard scalars and images."""

from __future__ import annotations

import math
import time
from typing import Any

import torch

from distill.data.distributed import mean_over_ranks
from distill.train.validation import image_grid


class StepLog:
    """The running loss terms, the progress bar's postfix and the TensorBoard scalars of
    ``run`` (the trainer's ``TrainingRun``)."""

    def __init__(self, run: Any):
        self.run = run
        self.running: dict[str, float] = {}
        self.t_last, self.n_last = time.perf_counter(), 0
        self.bad_frames = 0   # items replaced because their frame was bad (on_error=skip)

    def __call__(self, bar: Any, batch: dict[str, Any], out: Any, loss: Any,
                 grad_norm: float) -> dict[str, float]:
        run, tc, step, tb = self.run, self.run.tc, self.run.state.step, self.run.tb
        self.n_last += batch["image"].shape[0] * run.info.world_size
        if "n_skipped" in batch:   # from the batches: exact with loader workers too
            self.bad_frames += int(torch.as_tensor(batch["n_skipped"]).sum())
        terms = loss.scalars()
        log_now = step % tc.log_every_steps == 0 or step == 1
        if run.info.enabled and log_now:
            terms = mean_over_ranks(terms, run.info)
        for k, v in terms.items():
            if math.isfinite(v):
                self.running[k] = v if k not in self.running else 0.9 * self.running[k] + 0.1 * v
        bar.update(1)
        bar.set_postfix({k: f"{self.running[k]:.3f}" for k in ("total", "berhu", "ce")
                         if k in self.running})
        if tb is None:
            return terms
        for k in ("kendall_depth_weight", "kendall_seg_weight", "log_var_depth", "log_var_seg"):
            if k in terms:   # the Kendall weights every step
                tb.add_scalar(f"train/{k}", terms[k], step)
        if log_now:
            now = time.perf_counter()
            for k, v in terms.items():
                if not k.startswith(("kendall_", "log_var_")):
                    tb.add_scalar(f"train/{k}", v, step)
            for g in run.optimizer.param_groups:
                tb.add_scalar(f"train/lr/{g.get('name', 'group')}", g["lr"], step)
            tb.add_scalar("train/grad_norm", grad_norm, step)
            tb.add_scalar("train/samples_per_s", self.n_last / max(now - self.t_last, 1e-9), step)
            self.t_last, self.n_last = now, 0
        if tc.image_every_steps and step % tc.image_every_steps == 0:
            tb.add_image("train/images", image_grid(batch, out), step)
        return terms
