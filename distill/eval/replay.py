"""``distill run``: replay a frame store, a ROS bag or the synthetic world through the fusion
runtime, per configuration.

Each configuration (``L``, ``L+S``, ``L+D``, ...) gets its own :class:`FusionPipeline` over
the same frames. Per configuration and frame the lethal cells of the costmap are compared
with the previous frame, with a reference configuration (``L`` by default, as the paper
does) and, where the store has truth (``map.yaml`` + ``dynamic.csv``), with the true
occupancy of the window. The depth model is an export bundle / foreign-model YAML
(``backend=onnx``), a checkpoint (``backend=torch``) or the store's own teacher labels
(``backend=labels``: the paper's DA3 path, calibrated per frame).

Metrics per configuration (``metrics.json``, ``table.md``):
occupied lethal cells (mean, std, change against the reference), normalised occupancy
jitter between frames (symmetric difference / cells) split into the robot's motion and
flicker, centroid drift between frames (m), IoU / detection rate / false-positive rate
against the reference, and against the truth: precision (exact and within one cell),
recall of what any sensor of the robot could see (one denominator for all), of what the
configuration's own sensors could see and of the whole window, IoU, and the false lethal
cells by source, true class and cause (:mod:`distill.eval.truth`, the
harness's truth metrics; docs/runtime.md "Truth metrics"); the scale's coefficient of
variation and health counts, and the mean time per stage.

The frame sources and the label backend live in :mod:`distill.eval.sources`, the overlay
picture (and :func:`_cells`, the lethal cells as lattice indices, which it needs too) in
:mod:`distill.eval.overlay`, the summary arithmetic and the text tables in
:mod:`distill.eval.replay_table` (split off to keep each module readable in one sitting);
every name they define is re-exported here, so imports from this module keep working.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from distill.config import check_option, runtime_base
from distill.core.errors import InputError

# the sources', overlay's and tables' names, re-exported: they were defined here
from distill.eval.overlay import (  # noqa: F401
    OVERLAY_COLOURS,
    OVERLAY_SCALE,
    _cells,
    _panel,
    _rank,
    _text,
    overlay,
)
from distill.eval.replay_table import (  # noqa: F401
    _add,
    _f,
    _mean,
    _pct,
    _pct_change,
    _ratio,
    _summary,
    side_by_side,
    table,
)
from distill.eval.sources import (  # noqa: F401
    BagSource,
    FrameListSource,
    LabelBackend,
    StoreSource,
    SyntheticSource,
    _length,
    _lidar_spec,
)
from distill.eval.truth import (
    NEAR_M,
    FrameScorer,
    MarkRecord,
    SceneTruth,
    jitter_split,
)
from distill.runtime.animation import save_gif
from distill.runtime.backend import build_backend
from distill.runtime.costmap import INSCRIBED, LETHAL
from distill.runtime.pipeline import (
    CONFIGS,
    FusionPipeline,
    PipelineConfig,
    RuntimeFrame,
    named_config,
)

log = logging.getLogger(__name__)


def _centroid(cells: set[tuple[int, int]]) -> np.ndarray | None:
    if not cells:
        return None
    return np.asarray(list(cells), np.float64).mean(0)


def replay(source: Any, configs: list[str], backend: Any = None,
           reference: str = "L", base: PipelineConfig | None = None, out: Path | None = None,
           bag: bool = False, progress: bool = True, semantics: Any = None,
           labels: str = "model") -> dict[str, Any]:
    """Replay ``source`` (a :class:`StoreSource`, a :class:`SyntheticSource` or a frame
    store path) through one pipeline per configuration; returns the metrics. ``progress``:
    a bar over the frames (on stderr). ``semantics``
    (:class:`~distill.runtime.semantics.Semantics`): a detector, refined on events, gives
    the class-aware configurations their labels; its cost and trigger rate are reported.

    ``labels``: ``model`` (what a robot has: the pipelines never see the frames' own labels;
    the depth model's head, or a detector, gives them) or ``truth`` (the frames' labels, in
    place of the model's too: an oracle, named so in the table). Every configuration's
    summary names its ``label_source`` (:func:`label_source`)."""
    if labels not in LABEL_MODES:
        raise InputError(f"labels={labels!r}: one of {list(LABEL_MODES)}")
    oracle = labels == "truth"
    if isinstance(source, str | Path):
        source = StoreSource(source)
    unknown = [c for c in configs if c not in CONFIGS]
    if unknown:
        raise InputError(f"configs {unknown}: known configurations {list(CONFIGS)}")
    if reference not in configs:
        configs = [reference, *configs]
    teacher_labels = backend if isinstance(backend, LabelBackend) else None
    base = base or PipelineConfig()
    pipes = {c: FusionPipeline(named_config(c, base),
                               backend if CONFIGS[c]["use_learned"] else None,
                               frame_labels_first=oracle)
             for c in configs}
    truth_map = source.truth_map
    scene_truth = getattr(source, "scene_truth", None)
    if scene_truth is None and truth_map is not None:
        scene_truth = SceneTruth(truth_map)   # degraded: every true cell opaque
    per: dict[str, dict[str, list[float]]] = {c: {} for c in configs}
    prev: dict[str, set] = {}
    prev_c: dict[str, np.ndarray | None] = {}
    prev_cover: dict[str, tuple] = {}
    records = {c: MarkRecord() for c in configs}   # who last marked each cell (harness)
    last: dict[str, Any] = {}
    truth_counts = {"frames_without_true_depth": 0, "frames_without_labels": 0}
    frames_done = 0
    gif: list[np.ndarray] = []
    sink = None
    if bag:
        if out is None:
            raise InputError("bag=true needs an output folder")
        import shutil

        from distill.runtime.ros_messages import BagSink

        out.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(out / "replay_bag", ignore_errors=True)   # the writer wants a new path
        sink = BagSink(out / "replay_bag")
    frames = source.frames(with_gt=True) if scene_truth is not None else \
        ((*f, None) for f in source.frames())
    from tqdm import tqdm

    frames = tqdm(frames, total=_length(source), unit="frame", disable=not progress,
                  desc=f"replay {getattr(source, 'name', '')} ({len(configs)} configs)")
    sem_steps: list[Any] = []
    for frame, teacher, moving, gt in frames:
        if teacher_labels is not None:
            teacher_labels.current = teacher
        if semantics is not None:
            frame = with_semantics(frame, semantics, source, base, sem_steps)
        # the frame's own labels stay with the harness unless asked for (an oracle)
        seen = frame if oracle else dc_replace(frame, labels=None)
        results = {c: p.step(seen) for c, p in pipes.items()}
        cells = {c: _cells(r.costmap, pipes[c].costmap.origin_cell)
                 for c, r in results.items()}
        ref = cells[reference]
        # the harness's per-frame geometry and truth (distill.eval.truth), shared by the
        # configurations; none of it runs inside the pipelines
        scorer = FrameScorer(frame, scene_truth, moving, gt)
        truth = None
        if scene_truth is not None:
            truth_counts["frames_without_true_depth"] += gt is None
            truth_counts["frames_without_labels"] += frame.labels is None
            ft = scorer.truth(pipes[reference])
            truth = _cells(np.where(ft.truth, LETHAL, 0), ft.origin_cell)
            truth_dist = ft.dist   # m from every window cell to the nearest true obstacle
        for c, r in results.items():
            m = per[c]
            a = cells[c]
            _add(m, "occupied", len(a))
            _add(m, "inflated", int((r.costmap > 0).sum()))   # lethal + inflation cells
            window = r.costmap.size
            win = (tuple(pipes[c].costmap.origin_cell), r.costmap.shape)
            cover = scorer.cover(pipes[c])
            if c in prev:
                n = max(len(a), 1)
                split = jitter_split(a, prev[c], win, prev_cover[c][0], cover,
                                     prev_cover[c][1])
                _add(m, "jitter", len(a ^ prev[c]) / n)
                _add(m, "jitter_motion", split["motion"] / n)
                _add(m, "flicker", split["flicker"] / n)
                _add(m, "jitter_other", split["other"] / n)
                c0, c1 = prev_c[c], _centroid(a)
                if c0 is not None and c1 is not None:
                    _add(m, "centroid_drift_m", float(np.linalg.norm(c1 - c0))
                         * pipes[c].cfg.costmap.resolution)
            prev[c], prev_c[c], prev_cover[c] = a, _centroid(a), (win, cover)
            inter = len(a & ref)
            _add(m, "iou_ref", inter / max(len(a | ref), 1))
            _add(m, "detection_ref", inter / len(ref) if ref else math.nan)
            _add(m, "fpr_ref", len(a - ref) / max(window - len(ref), 1))
            if truth is not None:
                for k, v in scorer.metrics(r, pipes[c], records[c]).items():
                    _add(m, k, v)
                _add(m, "iou_truth", len(a & truth) / max(len(a | truth), 1))
                for k, v in false_positives(r, pipes[c], cells.get(_counterpart(c)), a, truth,
                                            truth_dist).items():
                    _add(m, k, v)
            if r.scale is not None and r.scale.scale is not None:
                _add(m, "scale", r.scale.scale)
            for k, v in r.timings_ms.items():
                _add(m, f"ms_{k}", v)
            infl = pipes[c].costmap.mean_inflation_radius()
            if infl is not None:
                _add(m, "inflation_m", infl)
            _add(m, "coverage", r.coverage)
            _add(m, "learned_fraction", r.learned_fraction)
            last[c] = r
        if out is not None:
            gif.append(overlay(results, pipes, configs, cells, truth, frames_done,
                               frame.pose[2], getattr(source, "name", "")))
        if sink is not None:
            sink.write_frame(frame)
            for c, r in results.items():
                sink.write(c, r, pipes[c].cfg.costmap.resolution)
        frames_done += 1
    if sink is not None:
        sink.close()
    summary = {c: {**_summary(per[c], per[reference], last[c]),
                   "label_source": label_source(c, pipes[c], "truth" if oracle else "model",
                                                semantics)}
               for c in configs}
    result = {"source": source.name, "frames": frames_done,
              "reference": reference, "truth": truth_map is not None,
              "backend": getattr(backend, "name", None), "configs": summary}
    if scene_truth is not None:
        result.update(truth_mode=scene_truth.mode, truth_note=scene_truth.note,
                      truth_counts=truth_counts)
    if semantics is not None:
        result["semantics"] = _semantics_summary(semantics, sem_steps)
    result["warnings"] = _health(configs, per, last, pipes, summary,
                                 result.get("semantics"), frames_done)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(result, indent=2, default=float))
        (out / "table.md").write_text(table(result) + "\n")
        if gif:
            cv2.imwrite(str(out / "costmap_overlay.png"), cv2.cvtColor(gif[-1],
                                                                       cv2.COLOR_RGB2BGR))
            save_gif(gif, out / "costmap_overlay.gif")
    return result



def _health(configs: list[str], per: dict[str, dict[str, list[float]]], last: dict[str, Any],
            pipes: dict[str, FusionPipeline], summary: dict[str, dict[str, Any]],
            semantics: dict[str, Any] | None, frames: int) -> list[str]:
    """No silent zero (:mod:`distill.eval.health`): each learned configuration's counts
    into its summary (``learned_health``), and one logged line per configuration (or
    detector) that gave nothing."""
    from distill.eval.health import detector_health, learned_health

    lines = []
    for c in configs:
        if not CONFIGS[c]["use_learned"] or c not in last:
            continue
        est = last[c].scale
        fractions = per[c].get("learned_fraction", [])
        counts, line = learned_health(c, len(fractions),
                                      sum(1 for v in fractions if not v > 0),
                                      {} if est is None else est.counts, pipes[c].counts,
                                      pipes[c].cfg.calibration.eps)
        summary[c]["learned_health"] = counts
        if line:
            lines.append(line)
    det = detector_health(semantics, frames)
    if det:
        lines.append(det)
    for line in lines:
        log.warning(line)
    return lines


LABEL_MODES = ("model", "truth")
LABEL_SOURCES = ("model", "detector", "segmenter", "none", "truth")


def label_source(config: str, pipe: FusionPipeline, labels: str, semantics: Any) -> str:
    """Where configuration ``config``'s runtime got its labels: ``truth`` (the frames' own:
    ``labels=truth``, or ``semantics.kind=truth`` for a class-aware configuration),
    ``segmenter`` / ``detector`` (a class-aware configuration's semantics), ``model`` (the
    depth model's segmentation head, in at least one frame: the pipeline counts whose
    labels it used) or ``none``."""
    if labels == "truth":
        return "truth"
    if CONFIGS[config].get("class_aware") and semantics is not None:
        if isinstance(semantics, TrueLabels):
            return "truth"
        return "segmenter" if getattr(semantics, "segmenter", None) is not None else "detector"
    return pipe.label_source()


class TrueLabels:
    """``semantics.kind=truth``: the frame's own labels (the synthetic world's, or a
    store's) drive the class-aware inflation, the bound that a detector's labels and the
    student's head are measured against."""

    detector = segmenter = None


def with_semantics(frame: RuntimeFrame, semantics: Any, source: Any, base: PipelineConfig,
                    steps: list[Any]) -> RuntimeFrame:
    """``frame`` with the detector's labels for the class-aware inflation (a simulated
    detector is fed the live render first), or its own labels (:class:`TrueLabels`)."""
    if isinstance(semantics, TrueLabels):
        if frame.labels is None:
            raise InputError(f"semantics.kind=truth: {getattr(source, 'name', 'the source')} "
                             "has no labels (a synthetic scene or a store with labels has)")
        return dc_replace(frame, class_labels=frame.labels)

    det = semantics.detector
    if hasattr(det, "feed"):
        if getattr(source, "view", None) is None:
            raise InputError("semantics.kind=sim needs the synthetic world rendered live "
                             "(synthetic.scenes=[...]): it detects from the render's truth")
        det.feed(source.view, source.index)
    step = semantics.frame_labels(frame.rgb, frame.tof, frame.conf, base.validity)
    steps.append(step)
    return dc_replace(frame, class_labels=step.labels)


def _semantics_summary(semantics: Any, steps: list[Any]) -> dict[str, Any]:
    """The detector's and segmenter's mean cost per frame and how often the trigger fired."""
    from collections import Counter

    if isinstance(semantics, TrueLabels):
        return {"kind": "truth"}
    n = max(len(steps), 1)
    reasons = Counter(r if r.startswith(("new", "refresh")) else r.rsplit(" ", 1)[0]
                      for s in steps for r in s.fired)
    fired = sum(1 for s in steps if s.fired)
    return {"kind": "detector", "frames": len(steps),
            "refined": semantics.segmenter is not None,
            "trigger_rate": fired / n if semantics.segmenter is not None else None,
            "reasons": dict(reasons),
            "ms_detector": sum(s.ms["detector"] for s in steps) / n,
            "ms_segmenter": sum(s.ms["segmenter"] for s in steps) / n,
            "ms_segmenter_when_fired": (sum(s.ms["segmenter"] for s in steps) / fired
                                        if fired else None),
            "boxes_per_event": (sum(s.refined for s in steps) / fired if fired else None),
            "detections": sum(s.detections for s in steps) / n}


def _counterpart(config: str) -> str | None:
    """The same sources without learned depth (to attribute cells to learned depth)."""
    return {"L+D": "L+S", "D": "S", "L+D+dyn": "L+S", "A2": "Base", "A3": "A1",
            "A5": "Base"}.get(config)


def false_positives(res: Any, pipe: FusionPipeline, without_learned: set | None,
                    lethal: set, truth: set, truth_dist: np.ndarray) -> dict[str, float]:
    """Where the false obstacles come from, per frame (cells):

    - ``fp_sensor``: false lethal cells that the same sources without learned depth mark
      too (LiDAR / ToF artefacts such as multipath);
    - ``fp_fill``: false lethal cells added by learned depth within ``NEAR_M`` of a true
      obstacle (sensor-invalid regions filled, but misplaced);
    - ``fp_hallucination``: false lethal cells added by learned depth farther than that
      (obstacles invented in free space);
    - ``fp_inflation``: cells the inflation makes untraversable (inscribed cost) although
      they are farther than the inscribed radius plus one cell from any true obstacle.
    Configurations without learned depth put every false lethal cell in ``fp_sensor``.
    """
    oc = pipe.costmap.origin_cell
    fp = lethal - truth
    learned = pipe.cfg.use_learned
    base = without_learned if (learned and without_learned is not None) else None
    out = {"fp_sensor": 0.0, "fp_fill": 0.0, "fp_hallucination": 0.0}
    for r, c in fp:
        if not learned or (base is not None and (r, c) in base):
            out["fp_sensor"] += 1
            continue
        d = truth_dist[r - oc[1], c - oc[0]]
        out["fp_fill" if d <= NEAR_M else "fp_hallucination"] += 1
    cm = pipe.cfg.costmap
    blocked = (res.costmap == INSCRIBED) & (truth_dist > cm.inscribed_radius + cm.resolution)
    out["fp_inflation"] = float(blocked.sum())
    return out


def _backend(kind: str, path: str | None, teacher_kind: str | None):
    kinds = ("labels", "onnx", "torch", "tensorrt", "none")
    if kind not in kinds:
        raise InputError(f"backend.kind={kind}: one of {', '.join(kinds)}")
    if kind == "labels":
        if teacher_kind is None:
            raise InputError("backend.kind=labels needs teacher labels in the source (a frame "
                         "store labelled with distill label); for a bag or an unlabelled store "
                         "use backend.kind=onnx backend.path=<bundle>, or configs without "
                         "learned depth with backend.kind=none")
        return LabelBackend(teacher_kind)
    return build_backend(kind, path)


def build_semantics(sec: Any, seed: int) -> Any:
    """``run.semantics``: None (``kind: none``), or a :class:`Semantics` over the simulated
    detector (``sim``) or an ONNX detector YAML (``onnx``), refined on events when
    ``refine`` is true (the paper's P3; else P2) by an ONNX segmenter (``segmenter``), or
    with ``sim`` and no segmenter YAML by the simulated masks."""
    from omegaconf import OmegaConf

    from distill.config import to_dataclass
    from distill.runtime.semantics import Semantics
    from distill.runtime.trigger import EventTrigger, TriggerConfig

    sec = OmegaConf.to_container(sec, resolve=True) if not isinstance(sec, dict) else sec
    kind = str(sec.get("kind") or "none")
    if kind == "none":
        return None
    if kind == "truth":
        return TrueLabels()
    refine = bool(sec.get("refine"))
    if sec.get("segmenter") and not refine:   # never ignored in silence
        raise InputError(f"semantics.segmenter={sec['segmenter']} refines only with "
                         f"semantics.refine=true (the P3 stack); set it, or drop the segmenter")
    if sec.get("detector") and kind != "onnx":
        raise InputError(f"semantics.detector={sec['detector']} is an ONNX detector: it "
                         f"needs semantics.kind=onnx (kind={kind} detects without it)")
    boxes = str(sec.get("refine_boxes") or "event")
    trigger = EventTrigger(to_dataclass(TriggerConfig, sec.get("trigger") or None,
                                        "run.semantics.trigger"))
    if trigger.cfg.entropy_above is not None:
        raise InputError("run.semantics.trigger.entropy_above: a replay has no segmentation "
                         "entropy to give the trigger (P3's relative-depth model has no "
                         "segmentation head); the rule serves callers of EventTrigger.update "
                         "that pass one")
    if kind == "sim":
        from distill.data.synthetic.detector import SimDetectorConfig, SimulatedDetector

        det = SimulatedDetector(to_dataclass(SimDetectorConfig, sec.get("sim") or None,
                                             "run.semantics.sim"), seed)
        seg = None
        if refine:   # the simulated masks, or a real segmenter on the simulated boxes
            seg = det
            if sec.get("segmenter"):
                from distill.runtime.segmenter import OnnxSegmenter

                seg = OnnxSegmenter(str(sec["segmenter"]))
        return Semantics(det, seg, trigger, boxes)
    if kind == "onnx":
        from distill.runtime.detector import OnnxDetector
        from distill.runtime.segmenter import OnnxSegmenter

        if not sec.get("detector"):
            raise InputError("semantics.kind=onnx: give semantics.detector=<detector YAML>")
        if refine and not sec.get("segmenter"):
            raise InputError("semantics.refine=true: give semantics.segmenter=<segmenter YAML>")
        return Semantics(OnnxDetector(str(sec["detector"])),
                         OnnxSegmenter(str(sec["segmenter"])) if refine else None, trigger,
                         boxes)
    raise InputError(f"semantics.kind={kind}: one of none, truth, sim, onnx")


def run(cfg: Any) -> int:
    configs = [str(c) for c in cfg.configs]
    base = runtime_base(cfg, "run")   # bad settings are reported before a frame is read
    kind = str(cfg.backend.kind)
    if cfg.get("store") and cfg.rosbag.get("bag"):
        raise InputError("give store=<frame store> or rosbag.bag=<bag>, not both")
    if cfg.get("store"):
        sources = {Path(str(cfg.store)).name: StoreSource(str(cfg.store), cfg.get("seq"),
                                                          cfg.get("max_frames"))}
    elif cfg.rosbag.get("bag"):
        from distill.config import to_dataclass
        from distill.data.convert import check_required, options_dict
        from distill.data.convert.rosbag import RosbagOptions

        check_required(cfg, ("rosbag.topics.rgb", "rosbag.topics.depth"), "run")
        bag = cfg.rosbag.bag
        bag = str(bag) if isinstance(bag, str) else [str(b) for b in bag]
        opts = to_dataclass(RosbagOptions, options_dict(cfg.rosbag, ("bag", "out")),
                            "run.rosbag")
        name = Path(bag if isinstance(bag, str) else bag[0]).stem
        sources = {name: BagSource(bag, opts, cfg.get("max_frames"))}
    elif cfg.synthetic.get("scenes"):
        syn = cfg.synthetic
        for sc in syn.scenes:
            check_option("scene", str(sc), "run.synthetic.scenes")
        sources = {str(sc): SyntheticSource(str(sc), int(syn.frames), int(syn.seed),
                                            tuple(syn.size) if syn.get("size") else None,
                                            int(syn.get("start") or 0))
                   for sc in syn.scenes}
    else:
        raise InputError("give store=<frame store>, rosbag.bag=<bag> (with rosbag.topics.*) "
                         "or synthetic.scenes=[corridor,lobby]")
    from omegaconf import OmegaConf

    from distill.eval.stacks import check_depth, cost, line, semantics_for, stack_spec

    stack = stack_spec(OmegaConf.to_container(cfg.stack, resolve=True)
                       if cfg.get("stack") is not None else None)
    sem_sec = semantics_for(stack, OmegaConf.to_container(cfg.semantics, resolve=True)
                            if cfg.get("semantics") is not None else {},
                            all(isinstance(s, SyntheticSource) for s in sources.values()))
    results = {}
    root = Path(str(cfg.out)) if cfg.get("out") else Path("runs") / "run"
    for name, src in sources.items():
        backend = _backend(kind, cfg.backend.get("path"), src.teacher_kind)
        needs_model = [c for c in configs if CONFIGS.get(c, {}).get("use_learned")]
        if needs_model and backend is None:
            raise InputError(f"configs {needs_model} need a depth model: backend.kind=onnx "
                             f"backend.path=export/<name> (or backend.kind=labels)")
        needs_lidar = [c for c in configs if CONFIGS.get(c, {}).get("use_lidar", True)]
        if needs_lidar and getattr(src, "no_lidar", None):
            without = [c for c in CONFIGS if not CONFIGS[c].get("use_lidar", True)]
            raise InputError(f"configs {needs_lidar} use the LiDAR, but {src.no_lidar}; "
                             f"add it, or replay configurations without it "
                             f"(configs=[{','.join(without)}])")
        check_depth(stack, backend, configs)
        out = root if (cfg.get("out") and len(sources) == 1) else root / name
        semantics = build_semantics(sem_sec, int(cfg.synthetic.get("seed") or 0))
        results[name] = replay(src, configs, backend, str(cfg.reference), base=base,
                               out=out, bag=bool(cfg.get("bag", False)),
                               progress=bool(cfg.get("progress", True)), semantics=semantics,
                               labels=str(cfg.get("labels") or "model"))
        if (results[name].get("semantics") or {}).get("kind") == "detector":
            sm = results[name]["semantics"]
            rate = "" if sm["trigger_rate"] is None else \
                f"; segmenter on {100 * sm['trigger_rate']:.1f} % of frames ({sm['reasons']})"
            print(f"semantics: {sm['detections']:.1f} detections per frame, detector "
                  f"{sm['ms_detector']:.1f} ms, segmenter {sm['ms_segmenter']:.1f} ms per "
                  f"frame on average{rate}")
        if stack.name is not None:
            simulated = (["depth"] if kind == "labels" else []) + \
                (["detector"] if sem_sec.get("kind") == "sim" else [])
            results[name]["stack"] = cost(stack, results[name], simulated)
            (out / "metrics.json").write_text(json.dumps(results[name], indent=2,
                                                         default=float))
            print(line(results[name]["stack"]))
        print(table(results[name]))
        print(f"wrote {out / 'metrics.json'}, {out / 'table.md'}, "
              f"{out / 'costmap_overlay.png'}, {out / 'costmap_overlay.gif'}"
              + (f", {out / 'replay_bag'} (mcap)" if cfg.get("bag") else "") + "\n")
    if len(results) > 1:
        text = side_by_side(results)
        root.mkdir(parents=True, exist_ok=True)
        (root / "side_by_side.md").write_text(text + "\n")
        print(text)
        print(f"wrote {root / 'side_by_side.md'}")
    return 0
