"""Nearest-stamp synchronisation of a stream to a reference stream, with a maximum skew.

For every reference stamp (the rgb images) the message of the other stream whose stamp is
nearest is picked, if it lies within ``max_skew_ns``; ties go to the earlier message. A
message may serve several reference frames (a 15 Hz depth stream under 30 Hz rgb); that is
counted as ``reused``. Every message of the stream gets exactly one fate:

* ``matched``: picked by at least one reference frame;
* ``beyond_skew``: no reference frame lies within the max skew of it;
* ``superseded``: some reference frame lies within the max skew, but each such frame had
  a nearer message (e.g. a stream faster than the reference).

Fates sum to the message count, so nothing is lost silently.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np


@dataclass
class StreamMatch:
    """The result of matching one stream to the reference stamps."""

    name: str
    max_skew_ns: int
    index: np.ndarray    # (n_ref,) int64: message index per reference frame, -1 = none
    skew_ns: np.ndarray  # (n_ref,) int64: |stamp difference| where matched, else -1
    fates: Counter[str]  # matched / beyond_skew / superseded (+ reused), per message

    @property
    def ok(self) -> np.ndarray:
        """(n_ref,) bool: reference frames that have a message within the max skew."""
        return self.index >= 0


def _nearest(sorted_stamps: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position in ``sorted_stamps`` of the nearest value to each query, and the distance."""
    pos = np.searchsorted(sorted_stamps, query, side="left")
    left = np.clip(pos - 1, 0, len(sorted_stamps) - 1)
    right = np.clip(pos, 0, len(sorted_stamps) - 1)
    d_left = np.abs(query - sorted_stamps[left])
    d_right = np.abs(sorted_stamps[right] - query)
    take_right = d_right < d_left
    return np.where(take_right, right, left), np.where(take_right, d_right, d_left)


def match_nearest(ref_ns: np.ndarray, stamps_ns: np.ndarray, max_skew_ns: int,
                  name: str) -> StreamMatch:
    """Match every reference stamp to the nearest message within ``max_skew_ns``."""
    ref = np.asarray(ref_ns, dtype=np.int64).reshape(-1)
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    index = np.full(ref.shape, -1, np.int64)
    skew = np.full(ref.shape, -1, np.int64)
    fates: Counter[str] = Counter(matched=0, beyond_skew=0, superseded=0, reused=0)
    if len(stamps) == 0:
        return StreamMatch(name, max_skew_ns, index, skew, fates)
    if len(ref) == 0:
        fates["beyond_skew"] = len(stamps)
        return StreamMatch(name, max_skew_ns, index, skew, fates)
    order = np.argsort(stamps, kind="stable")
    pos, dist = _nearest(stamps[order], ref)
    ok = dist <= max_skew_ns
    index[ok] = order[pos[ok]]
    skew[ok] = dist[ok]

    used = np.zeros(len(stamps), bool)
    used[index[ok]] = True
    ref_sorted = np.sort(ref)
    _, ref_dist = _nearest(ref_sorted, stamps)
    near_some_ref = ref_dist <= max_skew_ns
    fates["matched"] = int(used.sum())
    fates["superseded"] = int((~used & near_some_ref).sum())
    fates["beyond_skew"] = int((~used & ~near_some_ref).sum())
    fates["reused"] = int(ok.sum()) - fates["matched"]
    return StreamMatch(name, max_skew_ns, index, skew, fates)
