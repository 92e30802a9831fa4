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
from distill.data.framestore import FrameStore
from distill.eval.truth import (
    CAUSES,
    CLASS_KEYS,
    NEAR_M,
    PERSISTED_ORIGINS,
    SOURCES,
    FrameScorer,
    MarkRecord,
    SceneTruth,
    jitter_split,
)
from distill.runtime.animation import save_gif
from distill.runtime.backend import Inference, build_backend
from distill.runtime.costmap import INSCRIBED, LETHAL
from distill.runtime.pipeline import (
    CONFIGS,
    FusionPipeline,
    LidarSpec,
    PipelineConfig,
    RuntimeFrame,
    named_config,
)

log = logging.getLogger(__name__)


class LabelBackend:
    """The store's teacher labels as the depth model (set ``current`` per frame)."""

    name = "labels"

    def __init__(self, kind: str):
        self.kind = kind
        self.current: np.ndarray | None = None

    def infer(self, rgb: np.ndarray) -> Inference:
        if self.current is None:
            raise InputError("backend=labels: the frame has no teacher label")
        return Inference(np.asarray(self.current, np.float32), self.kind, None, 0.0)


class StoreSource:
    """Frames of one sequence of a frame store (truth: its map.yaml and dynamic.csv)."""

    def __init__(self, path: str | Path, seq: str | None = None,
                 max_frames: int | None = None):
        self.store = FrameStore(path)
        self.seq = seq or self.store.sequences[0]
        if self.seq not in self.store.sequences:
            raise InputError(f"seq={self.seq}: not in {self.store.root} (sequences "
                             f"{self.store.sequences})")
        self.max_frames = max_frames
        self.name = f"{self.store.root} / {self.seq}"
        self.teacher_kind = self.store.meta.teacher_kind
        # why the LiDAR cannot be replayed from this store (None: it can)
        self.no_lidar = None
        if not self.store.has("scan"):
            self.no_lidar = f"{self.store.root} has no LiDAR scans (no 'scan' modality)"
        elif self.store.meta.lidar is None:
            self.no_lidar = (f"{self.store.root / 'dataset.yaml'} has scans but no lidar block "
                             f"(beam angles, range limits, T_base_lidar; docs/frame_store.md)")
        self.truth_map = None
        self.dynamic: dict[int, np.ndarray] = {}
        if (self.store.root / self.seq / "map.yaml").is_file():
            from distill.data.true_occupancy import read_dynamic

            self.truth_map = self.store.read_map(self.seq)
            dyn = self.store.root / self.seq / "dynamic.csv"
            self.dynamic = read_dynamic(dyn) if dyn.is_file() else {}

    def frames(self, with_gt: bool = False):
        """(RuntimeFrame, teacher raw or None, moving objects (N, 7) or None) per frame, and
        with ``with_gt`` the true depth (metres, 0 = none; None when the store has none)."""
        from distill.data.framestore import FrameRef

        store, meta = self.store, self.store.meta
        spec = _lidar_spec(meta.lidar)
        mods = tuple(m for m in ("rgb", "tof", "conf", "scan", "teacher", "seg")
                     + (("gt",) if with_gt else ()) if store.has(m))
        for info in store.frame_infos(self.seq)[:self.max_frames]:
            fr = store.read(FrameRef(self.seq, info.index), mods)
            if fr.pose is None:
                raise InputError(f"{store.root}/{self.seq}: frame {info.index} has no pose; "
                                 f"the costmap needs the robot pose (frames.csv x, y, yaw)")
            out = (RuntimeFrame(fr.stamp_ns * 1e-9, fr.pose, meta.camera.K,
                                meta.T_base_camera, fr.rgb, fr.tof, fr.conf, fr.scan, spec,
                                fr.seg), fr.teacher, self.dynamic.get(info.index))
            yield (*out, fr.gt) if with_gt else out


def _lidar_spec(lid: Any) -> LidarSpec | None:
    """The runtime's LiDAR description from a store's ``Lidar`` (None: no LiDAR)."""
    return None if lid is None else LidarSpec(lid.angle_min, lid.angle_increment,
                                              lid.range_min, lid.range_max, lid.T_base_lidar)


class BagSource:
    """A ROS bag replayed directly, with the converters' topic mapping and synchronisation
    (:class:`distill.data.convert.rosbag.BagFrames`); a bag has no truth and no teacher."""

    def __init__(self, bag: Any, options: Any, max_frames: int | None = None):
        if not (options.topics.odom or options.tf_chain):
            raise InputError("rosbag: the costmap needs the robot pose: set rosbag.topics.odom "
                             "or rosbag.tf_chain (e.g. [odom, base_link])")
        self.bag, self.options = bag, options
        self.max_frames = max_frames
        first = bag if isinstance(bag, str | Path) else bag[0]
        self.name = f"rosbag {first}"
        self.teacher_kind = None
        self.truth_map = None
        self.dynamic: dict[int, np.ndarray] = {}

    def frames(self):
        """The bag is opened here (two passes), and closed when the frames end or stop."""
        from distill.data.convert.rosbag import BagFrames

        with BagFrames(self.bag, self.options) as bf:
            meta = bf.meta
            spec = _lidar_spec(meta.lidar)
            for n, (fi, frame, arr) in enumerate(bf.frames()):
                if self.max_frames is not None and n >= self.max_frames:
                    break
                if frame["pose"] is None:
                    raise InputError(f"{self.name}: frame {fi} has no pose within "
                                     f"rosbag.max_skew_ms.pose")
                yield (RuntimeFrame(frame["stamp"] * 1e-9, frame["pose"], meta.camera.K,
                                    meta.T_base_camera, arr["rgb"], arr["tof"], arr["conf"],
                                    arr.get("scan"), spec), None, None)


class SyntheticSource:
    """The synthetic world rendered live, frame by frame (truth: the scene itself)."""

    def __init__(self, scene: str, frames: int = 90, seed: int = 0,
                 size: tuple[int, int] | None = None, start: int = 0,
                 poses: list[tuple[float, tuple[float, float, float]]] | None = None,
                 scene_overrides: tuple[str, ...] = ()):
        """``poses`` ((t, (x, y, yaw)) per frame, e.g. a closed-loop drive) replace the
        scene's synthetic trajectory, which never leaves the path (a hazard route's path
        runs through its hazards); ``scene_overrides`` are ``scene.*`` overrides
        (``scene.layout_seed=3``)."""
        from distill.config import compose
        from distill.data.synthetic.world import SyntheticWorld, world_config

        over = [f"scene={scene}", "out=live", *scene_overrides]
        if size is not None:
            over += [f"rig.height={int(size[0])}", f"rig.width={int(size[1])}"]
        wc = world_config(compose("synth", over))
        self.world = SyntheticWorld(wc, seed=seed)
        self.poses = None if poses is None else list(poses)[start:start + int(frames)]
        self.n, self.start = int(frames) if poses is None else len(self.poses), int(start)
        if self.n < 1 or self.start < 0:
            raise InputError(f"synthetic: frames must be >= 1 and start >= 0, got {frames}, "
                             f"{start}")
        self.name = f"synthetic {scene} (seed {seed})"
        self.teacher_kind = wc.teacher.kind
        # the scene knows its glass and what crosses the LiDAR's scan plane
        self.scene_truth = SceneTruth.from_scene(self.world.scene, wc.band,
                                                 self.world.lidar.height)
        self.truth_map = self.scene_truth.band

    def frames(self, with_gt: bool = False):
        """As :meth:`StoreSource.frames` (the true depth is the render's)."""
        w, lid = self.world, self.world.lidar
        spec = LidarSpec(lid.angle_min, lid.angle_increment, lid.range_min, lid.range_max,
                         lid.T_base_lidar)
        for i in range(self.start, self.start + self.n):
            f = w.frame(i) if self.poses is None else w.render(i, *self.poses[i - self.start])
            moving = np.array([[obj, cls, *c] for obj, cls, c in f.moving], np.float64) \
                if f.moving else None
            out = (RuntimeFrame(f.stamp_ns * 1e-9, f.pose, w.camera.K, w.T_base_camera,
                                f.rgb, f.tof.depth, f.tof.conf, f.scan, spec, f.seg),
                   f.teacher, moving)
            self.view, self.index = f.view, i   # the render, for a simulated detector
            yield (*out, f.gt) if with_gt else out


class FrameListSource:
    """A source's frames held in memory, replayed as often as needed (a benchmark renders a
    live scene once and replays it through many pipelines). ``frames`` are the tuples that
    the source yields with ``with_gt=True``: (RuntimeFrame, teacher, moving, true depth).
    The pipelines only read the frames, so every replay sees the same arrays."""

    def __init__(self, frames: list[tuple], name: str, truth_map: Any = None,
                 scene_truth: SceneTruth | None = None, teacher_kind: str | None = None):
        self.cached = list(frames)
        self.name, self.truth_map, self.teacher_kind = name, truth_map, teacher_kind
        self.scene_truth = scene_truth
        self.dynamic: dict[int, np.ndarray] = {}

    @classmethod
    def of(cls, source: Any) -> FrameListSource:
        """Every frame of ``source`` (with the true depth where it has truth), read once."""
        with_gt = source.truth_map is not None
        frames = [tuple(f) if with_gt else (*f, None)
                  for f in (source.frames(with_gt=True) if with_gt else source.frames())]
        return cls(frames, source.name, source.truth_map, getattr(source, "scene_truth", None),
                   source.teacher_kind)

    def __len__(self) -> int:
        return len(self.cached)

    def frames(self, with_gt: bool = False):
        for f in self.cached:
            yield f if with_gt else f[:3]


def _cells(res_costmap: np.ndarray, origin_cell: tuple[int, int]) -> set[tuple[int, int]]:
    """Lethal cells as global (row, col) lattice indices (``origin_cell`` is (x, y) cells)."""
    r, c = np.nonzero(res_costmap == LETHAL)
    return set(zip((r + origin_cell[1]).tolist(), (c + origin_cell[0]).tolist(), strict=True))


def _centroid(cells: set[tuple[int, int]]) -> np.ndarray | None:
    if not cells:
        return None
    return np.asarray(list(cells), np.float64).mean(0)


def _length(source: Any) -> int | None:
    """How many frames ``source`` will give, where it knows (a bag does not)."""
    if isinstance(source, StoreSource):
        return len(source.store.frame_infos(source.seq)[:source.max_frames])
    if isinstance(source, SyntheticSource):
        return source.n
    if isinstance(source, FrameListSource):
        return len(source)
    return source.max_frames if isinstance(source, BagSource) else None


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
        counts, line = learned_health(c, per[c].get("learned_fraction", []),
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
    if pipe.counts.get("labels_frame", 0):
        return "truth"
    return "model" if pipe.counts.get("labels_model", 0) else "none"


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


def _add(m: dict[str, list[float]], k: str, v: float) -> None:
    m.setdefault(k, []).append(float(v))


def _mean(v: list[float] | None) -> float | None:
    if not v:
        return None
    a = np.asarray(v, np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else None


def _pct_change(a: float, ref: float) -> float | None:
    """``a`` against ``ref`` in per cent; None when the reference marks nothing (no
    percentage of zero)."""
    return float(100 * (a / ref - 1)) if ref > 0 else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else a / b


def _summary(m: dict[str, list[float]], ref: dict[str, list[float]], last) -> dict[str, Any]:
    occ = np.asarray(m["occupied"], np.float64)
    ref_occ = np.asarray(ref["occupied"], np.float64)
    scale = np.asarray(m.get("scale", []), np.float64)
    out = {
        "occupied_mean": float(occ.mean()), "occupied_std": float(occ.std()),
        "inflated_mean": _mean(m.get("inflated")),
        "occupied_delta_vs_ref": float(occ.mean() - ref_occ.mean()),
        "occupied_delta_vs_ref_pct": _pct_change(occ.mean(), ref_occ.mean()),
        "jitter": _mean(m.get("jitter")), "centroid_drift_m": _mean(m.get("centroid_drift_m")),
        "iou_ref": _mean(m.get("iou_ref")), "detection_ref": _mean(m.get("detection_ref")),
        "fpr_ref": _mean(m.get("fpr_ref")),
        "jitter_motion": _mean(m.get("jitter_motion")), "flicker": _mean(m.get("flicker")),
        "jitter_other": _mean(m.get("jitter_other")),
        "precision": _mean(m.get("precision")),
        "precision_1cell": _mean(m.get("precision_1cell")),
        "recall_observable": _mean(m.get("recall_observable")),
        "recall_observable_vs_ref": _ratio(_mean(m.get("recall_observable")),
                                           _mean(ref.get("recall_observable"))),
        "recall_seen": _mean(m.get("recall_seen")),
        "recall_seen_vs_ref": _ratio(_mean(m.get("recall_seen")),
                                     _mean(ref.get("recall_seen"))),
        "recall": _mean(m.get("recall")),
        "iou_truth": _mean(m.get("iou_truth")),
        "observable_cells": _mean(m.get("observable_cells")),
        "seen_cells": _mean(m.get("seen_cells")),
        "truth_cells": _mean(m.get("truth_cells")),
        "false_cells": _mean(m.get("false_cells")),
        "false_by_source": {k: _mean(m.get(f"false_by_source.{k}")) for k in SOURCES},
        "false_by_class": {k: _mean(m.get(f"false_by_class.{k}")) for k in CLASS_KEYS},
        "false_by_cause": {k: _mean(m.get(f"false_by_cause.{k}")) for k in CAUSES},
        "persisted_by_source": {k: _mean(m.get(f"persisted_by_source.{k}"))
                                for k in PERSISTED_ORIGINS},
        "false_positives": {k: _mean(m.get(k)) for k in ("fp_sensor", "fp_fill",
                                                         "fp_hallucination", "fp_inflation")},
        "coverage": _mean(m.get("coverage")), "learned_fraction": _mean(m.get("learned_fraction")),
        "inflation_m": _mean(m.get("inflation_m")),
        "scale_mean": float(scale.mean()) if len(scale) else None,
        "scale_cv": float(scale.std() / scale.mean()) if len(scale) > 1 else None,
        "ms": {k[3:]: _mean(v) for k, v in m.items() if k.startswith("ms_")},
        "counts": {k: int(v) for k, v in last.counts.items()},
    }
    if "person_cells" in m:   # a class-aware configuration on a source with people
        out["people"] = {k: _mean(m.get(f"person_{k}")) for k in ("precision", "recall",
                                                                  "cells")}
    if last.scale is not None:
        out["scale_health"] = {k: last.scale.counts.get(k, 0)
                               for k in ("fits", "gated", "held", "lost", "low_coverage")}
    return out


def _f(v: Any, pct: bool = False) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.1f}%" if pct else f"{v:.3g}"


def _pct(v: float | None) -> str:
    """A change in per cent; ``-`` when the reference marks nothing to compare with."""
    return "-" if v is None else f"{v:+.0f}%"


def table(result: dict[str, Any]) -> str:
    ref = result["reference"]
    head = ["config", "occupied", f"vs {ref}", "jitter", "flicker", "drift m", f"IoU {ref}",
            f"det {ref}", f"FPR {ref}"]
    if result["truth"]:
        head += ["precision", "prec. 1 cell", "seen recall", f"seen recall / {ref}",
                 "obs. recall", f"obs. recall / {ref}", "recall", "IoU truth", "false cells"]
    head += ["learned px", "infl. m", "scale CV", "ms"]
    lines = [f"{result['source']}: {result['frames']} frames"]
    if result.get("truth_note"):
        lines.append(f"({result['truth_note']})")
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c, s in result["configs"].items():
        name = f"{c} (oracle labels)" if s.get("label_source") == "truth" else c
        row = [name, f"{s['occupied_mean']:.0f} +- {s['occupied_std']:.0f}",
               f"{s['occupied_delta_vs_ref']:+.0f} ({_pct(s['occupied_delta_vs_ref_pct'])})",
               _f(s["jitter"]), _f(s.get("flicker")), _f(s["centroid_drift_m"]),
               _f(s["iou_ref"]), _f(s["detection_ref"], True), _f(s["fpr_ref"], True)]
        if result["truth"]:
            row += [_f(s["precision"], True), _f(s.get("precision_1cell"), True),
                    _f(s.get("recall_seen"), True), _f(s.get("recall_seen_vs_ref")),
                    _f(s.get("recall_observable"), True),
                    _f(s.get("recall_observable_vs_ref")), _f(s["recall"], True),
                    _f(s["iou_truth"]), _f(s.get("false_cells"))]
        total = sum(v for v in s["ms"].values() if v is not None)
        row += [_f(s["learned_fraction"], True), _f(s["inflation_m"]), _f(s["scale_cv"]),
                f"{total:.1f}"]
        lines.append("| " + " | ".join(row) + " |")
    if result["truth"]:
        lines += ["", "False lethal cells per frame, by source / true class / cause (a "
                  "persisted cell has the class and cause of its last marking; LiDAR cells "
                  "and unrecorded persisted cells have no class column):", ""]
        groups = (("false_by_source", SOURCES),
                  ("false_by_class", CLASS_KEYS[:-2]),   # lidar / persisted: no pixels
                  ("false_by_cause", CAUSES[1:-1]))
        head = ["config", "false"] + [k for _, keys in groups for k in keys]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for c, s in result["configs"].items():
            row = [c, _f(s.get("false_cells"))]
            for g, keys in groups:
                row += [_f((s.get(g) or {}).get(k)) for k in keys]
            lines.append("| " + " | ".join(row) + " |")
    people = {c: s["people"] for c, s in result["configs"].items() if s.get("people")}
    if people:
        lines += ["", "People, class-aware configurations (a lethal cell labelled person "
                  "within one cell of a true person; recall over the lethal cells there):", "",
                  "| config | person precision | person recall | person cells |",
                  "|---|---|---|---|"]
        lines += [f"| {c} | {_f(v['precision'], True)} | {_f(v['recall'], True)} | "
                  f"{_f(v['cells'])} |" for c, v in people.items()]
    return "\n".join(lines)


# the overlay's colours (RGB) and what they mean, in the legend's order
OVERLAY_COLOURS = {"LiDAR": (255, 255, 255), "ToF": (255, 150, 40), "learned": (60, 140, 255),
                   "inflated": (70, 70, 70), "truth (not marked)": (150, 30, 30)}
OVERLAY_SCALE = 3   # pixels per costmap cell


def _rank(c: str) -> int:
    """0: LiDAR only, 1: with the ToF, 2: with learned depth (who explains a cell first)."""
    f = CONFIGS[c]
    return 2 if f["use_learned"] else (1 if f["use_tof"] else 0)


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.42,
          colour: tuple[int, int, int] = (230, 230, 230)) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _panel(c: str, results: dict[str, Any], pipes: dict[str, FusionPipeline],
           cells: dict[str, set], truth: set | None, yaw: float) -> np.ndarray:
    """One configuration's costmap window, north up: truth it missed, inflation, its
    lethal cells coloured by the sources that explain them (a cell the LiDAR-only
    configuration also marks is LiDAR's), the robot's footprint and heading, a 1 m bar and
    its numbers for this frame."""
    r, pipe = results[c], pipes[c]
    h, w = r.costmap.shape
    ox, oy = pipe.costmap.origin_cell
    img = np.zeros((h, w, 3), np.uint8)
    if truth:
        rr = np.array([t[0] - oy for t in truth])
        cc = np.array([t[1] - ox for t in truth])
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        img[rr[ok], cc[ok]] = OVERLAY_COLOURS["truth (not marked)"]
    img[(r.costmap > 0) & (r.costmap < LETHAL)] = OVERLAY_COLOURS["inflated"]
    names = ("LiDAR", "ToF", "learned")
    own = cells[c]
    for cell in own:
        rank = min([_rank(o) for o in cells if _rank(o) <= _rank(c) and cell in cells[o]]
                   or [_rank(c)])
        img[cell[0] - oy, cell[1] - ox] = OVERLAY_COLOURS[names[rank]]
    img = np.ascontiguousarray(img[::-1])   # rows index +y: north up
    k = OVERLAY_SCALE
    img = cv2.resize(img, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
    res = pipe.cfg.costmap.resolution
    cx, cy = (w // 2) * k + k // 2, (h - 1 - h // 2) * k + k // 2
    rad = max(2, int(round(pipe.cfg.costmap.footprint_radius / res * k)))
    cv2.circle(img, (cx, cy), rad, (255, 60, 60), 1, cv2.LINE_AA)
    tip = (int(round(cx + 1.6 * rad * math.cos(yaw))), int(round(cy - 1.6 * rad * math.sin(yaw))))
    cv2.line(img, (cx, cy), tip, (255, 60, 60), 2, cv2.LINE_AA)
    bar = int(round(1.0 / res * k))   # 1 m
    y0 = h * k - 12
    cv2.line(img, (10, y0), (10 + bar, y0), (230, 230, 230), 2)
    _text(img, "1 m", (10 + bar // 2 - 10, y0 - 6))
    head = np.full((34, w * k, 3), 25, np.uint8)
    _text(head, c, (6, 14), 0.5)
    numbers = f"{len(own)} lethal cells"
    if truth is not None:
        prec = len(own & truth) / len(own) if own else float("nan")
        numbers += f", precision {100 * prec:.0f} %" if own else ", precision -"
    _text(head, numbers, (6, 29))
    return np.concatenate([head, img], 0)


def overlay(results: dict[str, Any], pipes: dict[str, FusionPipeline], configs: list[str],
            cells: dict[str, set] | None = None, truth: set | None = None, frame: int = 0,
            yaw: float = 0.0, title: str = "") -> np.ndarray:
    """One panel per configuration side by side (LiDAR only first, learned depth last),
    with a legend, the frame number and ``title``: RGB uint8."""
    if cells is None:
        cells = {c: _cells(results[c].costmap, pipes[c].costmap.origin_cell) for c in configs}
    order = sorted(configs, key=_rank)
    panels = [_panel(c, results, pipes, cells, truth, yaw) for c in order]
    gap = np.full((panels[0].shape[0], 4, 3), 90, np.uint8)
    row = np.concatenate([x for p in panels for x in (p, gap)][:-1], 1)
    foot = np.full((40, row.shape[1], 3), 25, np.uint8)
    _text(foot, f"{title}  frame {frame}".strip(), (6, 15), 0.45)
    x = 6
    for name, colour in OVERLAY_COLOURS.items():
        if name.startswith("truth") and truth is None:
            continue
        cv2.rectangle(foot, (x, 24), (x + 10, 34), colour, -1)
        _text(foot, name, (x + 14, 34))
        x += 14 + 8 * len(name) + 12
    cv2.circle(foot, (x + 5, 29), 5, (255, 60, 60), 1, cv2.LINE_AA)
    _text(foot, "robot, heading", (x + 14, 34))
    return np.concatenate([row, foot], 0)


def side_by_side(results: dict[str, dict[str, Any]]) -> str:
    """The live-replay table of several sequences, one block of columns per sequence."""
    names = list(results)
    configs = list(next(iter(results.values()))["configs"])
    truth = all(r["truth"] for r in results.values())
    per = ["occupied", "vs ref"] + (["precision", "prec. 1 cell", "obs. recall", "recall"]
                                    if truth else [])
    head = ["config"] + [f"{n}: {h}" for n in names for h in per]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in configs:
        row = [c]
        for n in names:
            s = results[n]["configs"][c]
            row += [f"{s['occupied_mean']:.0f}", _pct(s["occupied_delta_vs_ref_pct"])]
            if truth:
                row += [_f(s["precision"], True), _f(s.get("precision_1cell"), True),
                        _f(s.get("recall_observable"), True), _f(s["recall"], True)]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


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
    detector (``sim``) or an ONNX detector YAML (``onnx``), refined on events by the
    simulated or an ONNX segmenter when ``refine`` is true (the paper's P3; else P2)."""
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
        return Semantics(det, det if refine else None, trigger, boxes)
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
