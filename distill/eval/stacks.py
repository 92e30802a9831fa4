"""The paper's perception stacks P1-P4 as named configurations of a replay (conf/stack/).

A stack says which models run beside the fusion runtime: the depth model (a relative-depth
model calibrated by the ToF, or the distilled student with its segmentation head), a
detector every frame, and a promptable segmenter on events. It composes with the costmap
configurations (``distill run stack=P3 configs=[A5,L+D+dyn]``): :func:`semantics_for`
turns it into ``run.semantics``, :func:`check_depth` checks the depth model against it, and
:func:`cost` reports per frame what the stack costs (per-model latency, the trigger's rate
and cost, FPS) and the process's peak RSS.
"""

from __future__ import annotations

import resource
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from distill.core.errors import InputError

DEPTHS = ("relative", "student")


@dataclass(frozen=True)
class StackSpec:
    name: str | None = None          # P1..P4; None: no named stack
    depth: str | None = None         # relative | student
    detector: bool = False
    segmenter: bool = False

    def __post_init__(self) -> None:
        if self.name is not None and self.depth not in DEPTHS:
            raise InputError(f"stack {self.name}: depth must be one of {list(DEPTHS)}, got "
                             f"{self.depth!r}")
        if self.segmenter and not self.detector:
            raise InputError(f"stack {self.name}: a segmenter refines a detector's boxes "
                             "(segmenter: true needs detector: true)")


def stack_spec(sec: Any) -> StackSpec:
    """``run.stack`` (a mapping) as a :class:`StackSpec`."""
    from distill.config import to_dataclass

    return to_dataclass(StackSpec, sec or None, "run.stack")


def semantics_for(stack: StackSpec, semantics: dict[str, Any], synthetic: bool
                  ) -> dict[str, Any]:
    """``run.semantics`` for ``stack``: with a detector, the ONNX one where
    ``semantics.detector`` is given, else the simulated one (synthetic scenes only), refined
    when the stack has a segmenter; without one, no semantics. A ``semantics.kind`` that
    contradicts the stack is refused."""
    sem = dict(semantics)
    if stack.name is None:
        return sem
    kind = str(sem.get("kind") or "none")
    if not stack.detector:
        if kind != "none":
            raise InputError(f"stack={stack.name} runs no detector; semantics.kind={kind} "
                             "belongs to stack P2 or P3")
        return sem
    if kind not in ("none", "sim", "onnx"):
        raise InputError(f"stack={stack.name} takes its labels from a detector; "
                         f"semantics.kind={kind} contradicts it")
    if kind == "none":
        if sem.get("detector"):
            kind = "onnx"
        elif synthetic:
            kind = "sim"
        else:
            raise InputError(f"stack={stack.name} needs a detector: semantics.detector="
                             "<detector YAML> (or synthetic.scenes for the simulated one)")
    if kind == "onnx" and stack.segmenter and not sem.get("segmenter"):
        raise InputError(f"stack={stack.name} needs a segmenter: semantics.segmenter="
                         "<segmenter YAML>")
    sem.update(kind=kind, refine=stack.segmenter)
    return sem


def check_depth(stack: StackSpec, backend: Any, configs: list[str]) -> None:
    """The depth model and the configurations fit the stack: P4 runs a student (a model
    with a segmentation head), P1-P3 a relative-depth model without one; the class-aware
    configurations need a stack with labels."""
    from distill.runtime.pipeline import CONFIGS

    if stack.name is None:
        return
    seg = getattr(backend, "seg_name", None) is not None
    what = getattr(getattr(backend, "spec", None), "source", None) or \
        f"backend.kind={getattr(backend, 'name', None)}"
    if stack.depth == "student" and not seg:
        raise InputError(f"stack={stack.name} runs the student (depth and segmentation): "
                         f"{what} has no segmentation output; give backend.kind=onnx "
                         "backend.path=export/<bundle>")
    if stack.depth == "relative" and seg:
        raise InputError(f"stack={stack.name} runs a relative-depth model; {what} is a "
                         "student with a segmentation head (that is stack=P4)")
    aware = [c for c in configs if CONFIGS.get(c, {}).get("class_aware")]
    if aware and not (stack.detector or stack.depth == "student"):
        raise InputError(f"stack={stack.name} has no semantics for the class-aware "
                         f"configurations {aware}: use stack=P2, P3 or P4")


def peak_rss_mb() -> float:
    """This process's peak resident set size (MB): Linux's ``VmHWM``, which starts afresh
    with the program (``ru_maxrss`` keeps the parent's peak across fork and exec), else
    ``ru_maxrss``."""
    status = Path("/proc/self/status")
    if status.is_file():
        for row in status.read_text().splitlines():
            if row.startswith("VmHWM:"):
                return int(row.split()[1]) / 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024 * 1024 if sys.platform == "darwin" else 1024)


def cost(stack: StackSpec, result: dict[str, Any], simulated: list[str] | None = None
         ) -> dict[str, Any]:
    """What the stack costs per frame in a replay ``result`` (its first configuration with
    learned depth): depth-model, detector and segmenter latency (ms), the trigger rate and
    the segmenter's mean cost per frame and when it fires, the runtime's own ms, the total,
    FPS, and the process's peak RSS (MB; the replay's harness and source included).
    ``simulated``: the models that are simulated from the truth (``depth``, ``detector``),
    whose milliseconds are no real model's cost; the printed line says so."""
    from distill.runtime.pipeline import CONFIGS

    learned = [c for c in result["configs"] if CONFIGS.get(c, {}).get("use_learned")]
    conf = learned[0] if learned else next(iter(result["configs"]))
    ms = dict(result["configs"][conf]["ms"])
    depth = ms.pop("inference", None) or 0.0
    runtime = sum(v for v in ms.values() if v is not None)
    sem = result.get("semantics") or {}
    det = sem.get("ms_detector") or 0.0
    seg = sem.get("ms_segmenter") or 0.0
    total = depth + det + seg + runtime
    return {"name": stack.name, "config": conf, "ms_depth": depth,
            "ms_detector": det if stack.detector else None,
            "ms_segmenter_per_frame": seg if stack.segmenter else None,
            "ms_segmenter_when_fired": sem.get("ms_segmenter_when_fired"),
            "trigger_rate": sem.get("trigger_rate"), "ms_runtime": runtime,
            "ms_total": total, "fps": 1e3 / total if total > 0 else None,
            "peak_rss_mb": peak_rss_mb(), "simulated": list(simulated or [])}


def line(c: dict[str, Any]) -> str:
    """One printed line of :func:`cost`."""
    parts = [f"depth {c['ms_depth']:.1f} ms"]
    if c["ms_detector"] is not None:
        parts.append(f"detector {c['ms_detector']:.1f} ms")
    if c["ms_segmenter_per_frame"] is not None:
        fired = c["ms_segmenter_when_fired"]
        parts.append(f"segmenter {c['ms_segmenter_per_frame']:.1f} ms per frame (on "
                     f"{100 * (c['trigger_rate'] or 0):.1f} % of frames"
                     + (f", {fired:.1f} ms each)" if fired is not None else ")"))
    parts.append(f"runtime {c['ms_runtime']:.1f} ms")
    fps = "-" if c["fps"] is None else f"{c['fps']:.1f}"
    sim = c.get("simulated") or []
    return (f"stack {c['name']} ({c['config']}): " + ", ".join(parts)
            + f"; {c['ms_total']:.1f} ms per frame, {fps} FPS; peak RSS "
              f"{c['peak_rss_mb']:.0f} MB"
            + (f" (simulated {' and '.join(sim)}: no real model's cost; "
               "benchmarks/bench_stacks.py times real networks)" if sim else ""))
