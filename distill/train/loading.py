"""The training run's data: the dataset section from ``data=``, ``dataset.*`` or the recipe's
roles, the validation split, and the samplers and loader workers that make an interrupted
run resume on exactly the batches an uninterrupted one would see."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DistributedSampler, Sampler

from distill.config import ConfigError
from distill.data.dataset import FrameDataset, MixedDataset, build_dataset
from distill.data.distributed import DistInfo, barrier

log = logging.getLogger(__name__)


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


LOADER_TIMEOUT_S = 600  # a worker that delivers nothing for this long is an error, not a hang


def worker_options(num_workers: int) -> dict[str, Any]:
    """DataLoader worker settings. Workers are spawned: forking the training process (which
    runs thread pools: OpenMP, TensorBoard's writer) can deadlock a child on a lock held by
    another thread at fork time, and a fork server's children outlive a killed trainer.
    Spawned workers are the trainer's own children and exit with it."""
    if num_workers <= 0:
        return {"num_workers": 0}
    return {"num_workers": num_workers, "multiprocessing_context": "spawn",
            "worker_init_fn": quiet_worker, "timeout": LOADER_TIMEOUT_S}


def quiet_worker(_worker_id: int) -> None:
    """Loader workers use one OpenCV thread (torch already gives them one): on a small
    machine their thread pools would otherwise compete with the training step's. They
    ignore SIGINT: a terminal's Ctrl-C reaches the whole process group, and the trainer
    stops them itself after saving. SIGTERM keeps its default, which is how the loader
    (and the interpreter at exit) ends a worker that does not answer."""
    import signal

    import cv2

    cv2.setNumThreads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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
        log.info(f"data: roles {roles} (roles.<name>.path=... points a role at a frame store)")
        roles_dataset(cfg, roles, render=True, progress=bool(cfg.trainer.progress))
    barrier(info)
    data_cfg.update(roles_dataset(cfg, roles, render=False))
    return data_cfg


def val_dataset(data_cfg: dict[str, Any], val_split: str | None
               ) -> FrameDataset | MixedDataset | None:
    """The validation set, or None (said once) when the store(s) have no such split."""
    if not val_split:
        return None
    paths = [data_cfg.get("path")] if not data_cfg.get("mix") else [
        m.get("path") for m in data_cfg["mix"]]
    from distill.data.framestore import FrameStore

    missing = [p for p in paths if p and val_split not in FrameStore(p).meta.splits]
    if missing:
        log.warning(f"no validation: split {val_split!r} is not in {missing} (dataset.val_split)")
        return None
    return build_dataset({**data_cfg, "split": val_split}, aug=None)
