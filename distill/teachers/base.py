"""One interface for depth teachers: an RGB batch in, raw depth out, with its kind.

A teacher turns ``(B, H, W, 3)`` uint8 RGB frames into ``(B, H, W)`` float32 raw output at
the frames' resolution, of one :data:`~distill.data.framestore.TEACHER_KINDS` kind
(``metric_depth``, ``relative_depth``, ``relative_disparity``): the dataset aligns relative
output to metres per frame with the ToF (:mod:`distill.data.hybrid`). How the network wants
its input (size, aspect handling, normalisation) comes from :class:`TeacherInput`, never
from sizes hard-coded here; Depth Anything models, for example, take a 518-pixel short side
in multiples of 14 with ImageNet statistics.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from distill.core.errors import ConfigError
from distill.data.framestore import TEACHER_KINDS, Frame
from distill.runtime.network_input import (  # noqa: F401  (re-exported)
    BACKENDS,
    NetworkInput,
    output_to_frame,
    preprocess,
    to_frame_size,
)

# the network input and output rules live in distill.runtime.network_input (the runtime uses
# them too); re-exported here under the teachers' names
TeacherInput = NetworkInput


def check_kind(kind: str, where: str) -> str:
    if kind not in TEACHER_KINDS:
        raise ConfigError(f"{where}: teacher kind must be one of {list(TEACHER_KINDS)}, "
                          f"got {kind!r}")
    return kind


class Teacher(Protocol):
    """``predict(rgb, frames)``: frames are the store's frames of the batch (the simulated
    teacher reads their true depth; model teachers only use ``rgb``)."""

    kind: str
    name: str
    needs: tuple[str, ...]   # store modalities read besides rgb

    def predict(self, rgb: np.ndarray, frames: list[Frame]) -> np.ndarray: ...
