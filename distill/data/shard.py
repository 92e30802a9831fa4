"""Which share of a pass over a frame store one process does: ``shard=k/n`` (a SLURM array,
a cron on several machines), or the rank of a ``torchrun`` process group.

The frames are cut into batches in the store's order, and share ``k`` of ``n`` takes the
batches ``k, k + n, k + 2n, ...``. Every frame then lands in the same batch, with the same
neighbours, however many processes share the pass, so a teacher whose output depends on
its batch still writes the same labels as one process does.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from tqdm import tqdm

from distill.core.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class Shard:
    """Share ``index`` of ``count``; ``launcher`` says who split the work: ``none`` (one
    process), ``shard`` (an explicit ``shard=k/n``) or ``torchrun``."""

    index: int = 0
    count: int = 1
    launcher: str = "none"

    def __post_init__(self) -> None:
        if not 0 <= self.index < self.count:
            raise ConfigError(f"shard={self.index}/{self.count}: expected k/n with "
                              f"0 <= k < n")

    @property
    def split(self) -> bool:
        return self.count > 1

    @property
    def name(self) -> str:
        return f"{self.index}-of-{self.count}"

    def batches(self, items: list[T], batch_size: int) -> list[list[T]]:
        """This share's batches of ``items``: every ``count``-th batch from ``index``."""
        if batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {batch_size}")
        all_batches = [items[i:i + batch_size] for i in range(0, len(items), batch_size)]
        return all_batches[self.index::self.count]


def parse_shard(text: str | None) -> Shard:
    """``shard=k/n`` (``None``: the whole pass)."""
    if text is None or str(text).strip() in ("", "null", "None"):
        return Shard()
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not m:
        raise ConfigError(f"shard={text!r}: expected k/n (the k-th of n shares, from 0), "
                          f"e.g. shard=0/4")
    return Shard(int(m.group(1)), int(m.group(2)), "shard")


def resolve_shard(text: str | None, rank: int, world_size: int) -> Shard:
    """The share of this process: ``shard=k/n``, or its rank under ``torchrun``; not both."""
    shard = parse_shard(text)
    if world_size > 1:
        if shard.split:
            raise ConfigError(f"shard={text}: under torchrun (WORLD_SIZE={world_size}) "
                              f"each rank takes its own share; drop shard=")
        return Shard(rank, world_size, "torchrun")
    return shard


class ShareProgress:
    """One progress bar over a pass that several processes share. Under ``torchrun`` rank 0
    draws it for all ranks: the others write their counts to ``folder/progress-<rank>``
    (a few bytes per batch), which rank 0 adds to its own; the rate and the time to go are
    then the whole group's. A ``shard=k/n`` process, or one alone, draws its own share."""

    def __init__(self, folder: Path, shard: Shard, info: Any, total: int, desc: str,
                 enabled: bool = True):
        from distill.data.distributed import all_reduce_sum

        self.folder, self.info, self.done = Path(folder), info, 0
        self.group = shard.launcher == "torchrun" and info.enabled
        if self.group:
            total = int(all_reduce_sum([float(total)], info)[0])
        self.enabled = enabled
        self.bar = tqdm(total=total, desc=desc + (f" ({shard.count} ranks)" if self.group
                                                  else f" (shard {shard.index}/"
                                                  f"{shard.count})" if shard.split else ""),
                        unit="frame", disable=not enabled or (self.group and not info.main))

    def _file(self, rank: int) -> Path:
        return self.folder / f".progress-{rank}"

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        if not self.group:
            self.bar.update(n)
        elif not self.info.main:
            tmp = self._file(self.info.rank).with_suffix(".tmp")
            tmp.write_text(str(self.done))
            tmp.replace(self._file(self.info.rank))
        else:
            others = 0
            for r in range(1, self.info.world_size):
                try:
                    others += int(self._file(r).read_text())
                except (FileNotFoundError, ValueError):
                    pass
            self.bar.n = self.done + others
            self.bar.refresh()

    def wait(self) -> None:
        """Rank 0, done with its own share, goes on drawing the others' progress until the
        whole group's total is reached (call before the group's barrier)."""
        if self.group and self.enabled and self.info.main:
            while self.bar.n < self.bar.total:
                time.sleep(0.5)
                self.update(0)

    def close(self) -> None:
        """After the group's barrier: the bar ends at the whole total."""
        if self.group and self.enabled:
            if self.info.main:
                self.bar.n = self.bar.total
                self.bar.refresh()
            self._file(self.info.rank).unlink(missing_ok=True)
        self.bar.close()
