"""Depth sources of the closed-loop simulation: what the runtime gets as "learned depth".

* ``gt``: the world's true depth (metric), the upper bound (the paper's Gazebo depth);
* ``student``: an export bundle run with ONNX Runtime on the rendered RGB;
* ``teacher``: the simulated teacher's relative depth, calibrated by the ToF like any model;
* ``blind``: no depth at all (a lower bound, and the test that collisions are caught).

Every source goes through the same runtime configuration, so the costmap is built exactly as
on the robot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from distill.core.errors import InputError
from distill.eval.replay import LabelBackend
from distill.runtime.backend import build_backend

SOURCES = ("gt", "student", "teacher", "blind")


class DepthSource:
    """One named source; :meth:`feed` hands it the rendered frame before the pipeline runs."""

    def __init__(self, name: str, bundle: str | None = None, teacher_kind: str = "relative_depth"):
        if name not in SOURCES:
            raise InputError(f"sim.sources: {name!r} is not one of {list(SOURCES)}")
        self.name = name
        if name == "student":
            if not bundle:
                raise InputError("source student needs bundle=export/<name> (an export bundle: "
                                 "distill export checkpoint=...)")
            self.backend: Any = build_backend("onnx", bundle, threads=1)
        else:
            self.backend = LabelBackend("metric_depth" if name in ("gt", "blind")
                                        else teacher_kind)

    def feed(self, frame: Any) -> None:
        """Give the frame-derived sources their depth for this frame."""
        if self.name == "gt":
            self.backend.current = frame.gt
        elif self.name == "teacher":
            self.backend.current = frame.teacher
        elif self.name == "blind":
            self.backend.current = np.zeros_like(frame.gt)
