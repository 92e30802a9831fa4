"""``FusionPipeline.step(frame) -> StepResult``: the paper's per-frame runtime.

1. validity of the ToF pixels (:mod:`.validity`);
2. depth inference through a backend (:mod:`.backend`), resized to the depth grid;
3. scale calibration with the surviving ToF pixels (:mod:`.calibrate`);
4. fusion: ToF where valid, calibrated learned depth elsewhere (:mod:`.fuse`);
5. back-projection into an obstacle cloud in the base frame (:mod:`.backproject`);
6. the rolling costmap: LiDAR and depth observations, clearing then marking, inflation
   (:mod:`.costmap`).

The configuration (:class:`PipelineConfig`, the named configurations :data:`CONFIGS`) lives
in :mod:`.pipeline_config`, re-exported here. Which sources feed the costmap is
configuration: ``L`` (LiDAR only),
``L+S`` (LiDAR + the ToF sensor's valid depth), ``L+D`` (LiDAR + fused depth: ToF and
learned), ``D`` (fused depth only, no LiDAR), ``S`` (ToF only), ``source`` (learned depth
alone: the closed loop's default), and the paper's corridor
ablation: ``Base``/``A1`` (LiDAR + ToF with the fixed 0.09 m or corridor-width inflation),
``A2``/``A3`` (+ learned depth, the same two), ``A4`` (LiDAR + learned depth without the
ToF pixels, corridor-width), ``A5``/``A6`` (as A2/A4 with class-aware inflation), and
``L+D+dyn`` (L+D with dynamic inflation: people get a wider radius). Every result
carries the scale and its health, the per-pixel source map, the cloud, the costmap, the
clouds Nav2's observation sources take (:mod:`.observation_clouds`), per-stage timings and
counters of degraded input.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from distill.core.classes import GLASS
from distill.core.errors import InputError
from distill.core.validity import valid_mask
from distill.runtime.backproject import BackProjector, auto_stride
from distill.runtime.calibrate import ScaleCalibrator, ScaleEstimate, apply_scale
from distill.runtime.costmap import (
    NO_CLASS,
    SENSOR_DEPTH,
    Observation,
    RollingCostmap,
)
from distill.runtime.fuse import SOURCE_LEARNED, SOURCE_TOF, fuse, resize_prediction
from distill.runtime.observation_clouds import observation_clouds
from distill.runtime.pipeline_config import (  # noqa: F401  (re-exported)
    CONFIGS,
    RUNTIME_CONF,
    PipelineConfig,
    RuntimeSettings,
    _read_named,
    flat_settings,
    for_model_kind,
    named_config,
    with_settings,
)
from distill.runtime.safeguards import (
    FloorMargin,
    GroundRays,
    MarkPersistence,
    glass_contact_depth,
    pixel_drops,
    uncertain_pixels,
)
from distill.runtime.supervisor import Supervisor, disagreement


@dataclass
class LidarSpec:
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    T_base_lidar: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass
class RuntimeFrame:
    """One synchronised set of sensor data. Depth in metres; pose of the base in the world
    (x, y, yaw); K and T_base_camera of the depth grid (the RGB is registered to it)."""

    stamp_s: float
    pose: tuple[float, float, float]
    K: np.ndarray
    T_base_camera: np.ndarray
    rgb: np.ndarray | None = None
    tof: np.ndarray | None = None
    conf: np.ndarray | None = None
    scan: np.ndarray | None = None
    lidar: LidarSpec | None = None
    labels: np.ndarray | None = None   # (H, W) uint8 class ids of the depth grid, 255 none
                                       # (a store's labels; the model's own segmentation
                                       # is used when it has one)
    class_labels: np.ndarray | None = None   # (H, W) uint8 class ids for the class-aware
                                             # inflation only (a detector's boxes or masks,
                                             # 255 none); None: the labels above


@dataclass
class StepResult:
    stamp_s: float
    scale: ScaleEstimate | None       # None when no learned depth was asked for
    fused: np.ndarray | None          # (H, W) metres, 0 = none
    source: np.ndarray | None         # (H, W) SOURCE_* codes
    cloud: np.ndarray                 # (N, 3) base-frame obstacle points
    cloud_source: np.ndarray | None   # (N,) SOURCE_* of each point
    costmap: np.ndarray               # (rows, cols) uint8 Nav2 costs
    costmap_origin: tuple[float, float]
    timings_ms: dict[str, float]
    coverage: float                   # valid ToF fraction
    counts: dict[str, int]
    cloud_pixel: np.ndarray | None = None   # (N,) flat index of each point's pixel in the
                                            # working grid (None without depth)
    grid_stride: int = 1                    # working grid: every grid_stride-th pixel
    pending_cells: np.ndarray | None = None  # (rows, cols) window cells whose learned points
                                             # wait for persistence this update (they clear
                                             # their rays, they do not mark); None: none
    speed_limit: float = 1.0                # the supervisor's limit, a fraction of the top
                                            # speed (1: no doubt, or no supervisor)
    doubt: dict[str, Any] = field(default_factory=dict)   # the supervisor's evidence
    # what Nav2's observation sources get (base frame; :mod:`.observation_clouds`): the depth
    # points that marked this update, the points whose rays cleared, and the marking points
    # of a kept class (glass_keep)
    marking_cloud: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    clearing_cloud: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    kept_cloud: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))

    @property
    def learned_fraction(self) -> float:
        return 0.0 if self.source is None else float((self.source == SOURCE_LEARNED).mean())


def _yaw_of(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


class FusionPipeline:
    """One configuration of the runtime; ``backend`` is the depth model (its ``kind``, when
    it declares one, sets the calibration's: see :func:`for_model_kind`)."""

    def __init__(self, cfg: PipelineConfig | None = None, backend: Any = None,
                 frame_labels_first: bool = False):
        self.cfg = cfg or PipelineConfig()
        # the frame's labels before the model's own (an oracle row: the world's labels)
        self.frame_labels_first = bool(frame_labels_first)
        kind = getattr(backend, "kind", None)
        if kind is not None:
            self.cfg = for_model_kind(self.cfg, kind)
        self.backend = backend
        if self.cfg.use_learned and backend is None:
            raise InputError("use_learned needs a depth backend (or use L, S or L+S)")
        self.calibrator = ScaleCalibrator(self.cfg.calibration)
        self.supervisor = Supervisor(self.cfg.supervisor)
        self.floor = FloorMargin(self.cfg.safeguards)
        self.costmap: RollingCostmap | None = None
        self._projector: BackProjector | None = None
        self._projector_key: tuple | None = None
        self._ground: tuple[BackProjector, GroundRays] | None = None
        self.last_stamp: float | None = None
        self.counts = {"frames": 0, "no_tof": 0, "no_confidence": 0, "no_scan": 0,
                       "out_of_order": 0, "all_invalid_tof": 0, "no_scale": 0}
        guard = self.cfg.safeguards
        self.persistence = None if guard.persistence is None else MarkPersistence(
            *guard.persistence, (self.cfg.costmap.height_cells, self.cfg.costmap.width_cells))

    def label_source(self) -> str:
        """Whose labels this pipeline used so far: ``truth`` (a frame's own, in any frame),
        ``model`` (the depth model's head) or ``none``."""
        if self.counts.get("labels_frame"):
            return "truth"
        return "model" if self.counts.get("labels_model") else "none"

    def clear_costmap(self) -> None:
        """Forget the costmap's marks and the persistence history (a recovery: the robot
        rebuilds its map from what it sees next)."""
        if self.costmap is not None:
            self.costmap.clear()
        if self.persistence is not None:
            self.persistence.history[:] = 0

    def _stride(self, frame: RuntimeFrame) -> int:
        if self.cfg.cloud.stride is not None:
            return int(self.cfg.cloud.stride)
        cm = self.cfg.costmap
        return auto_stride(frame.K, cm.resolution, cm.obstacle_max_range)

    def _projector_for(self, frame: RuntimeFrame, shape: tuple[int, int], k: int
                       ) -> BackProjector:
        """Rays of the working grid: pixel (u', v') is pixel (k u', k v') of the depth grid,
        so its intrinsics are K with focal lengths and principal point divided by k."""
        key = (shape, k, np.asarray(frame.K).tobytes(),
               np.asarray(frame.T_base_camera).tobytes())
        if key != self._projector_key:
            K = np.asarray(frame.K, np.float64).copy()
            K[:2, :] /= k
            K[2, :] = (0.0, 0.0, 1.0)
            self._projector = BackProjector(K, shape, frame.T_base_camera,
                                            replace(self.cfg.cloud, stride=1))
            self._projector_key = key
        return self._projector

    def step(self, frame: RuntimeFrame) -> StepResult:
        cfg, t = self.cfg, {}
        self.counts["frames"] += 1
        if self.last_stamp is not None and frame.stamp_s < self.last_stamp:
            self.counts["out_of_order"] += 1   # processed; the scale hold uses its own stamp
        self.last_stamp = frame.stamp_s if self.last_stamp is None else max(self.last_stamp,
                                                                            frame.stamp_s)
        x, y, yaw = frame.pose
        if self.costmap is None:
            cm = cfg.costmap if not cfg.safeguards.glass_keep else replace(
                cfg.costmap, keep_classes=(*(cfg.costmap.keep_classes or ()), GLASS))
            self.costmap = RollingCostmap(cm, (x, y))
        want_depth = cfg.use_tof or cfg.use_learned
        fused = source = None
        doubt: dict[str, Any] = {}
        est = None
        coverage = 0.0
        cloud = np.zeros((0, 3), np.float32)
        cloud_src = cloud_cls = cloud_pix = pending_cells = None
        stride = 1
        if want_depth:
            t0 = time.perf_counter()
            full_shape = self._grid_shape(frame)
            k = self._stride(frame)
            tof = np.zeros(full_shape, np.float32) if frame.tof is None else \
                np.asarray(frame.tof, np.float32)
            if frame.tof is None:
                self.counts["no_tof"] += 1
            conf = frame.conf
            if conf is None and frame.tof is not None:
                self.counts["no_confidence"] += 1
            # the working grid: every k-th pixel (k = 1 keeps them all), copied once into
            # contiguous arrays: every stage below reads them, and strided reads cost more
            # than the copy
            tof_w = np.ascontiguousarray(tof[::k, ::k])
            conf_w = None if conf is None else np.ascontiguousarray(np.asarray(conf)[::k, ::k])
            valid, _ = valid_mask(tof_w, conf_w, cfg.validity)
            tof_valid = valid
            if not cfg.use_tof:
                valid = np.zeros(tof_w.shape, bool)
            coverage = float(tof_valid.mean())
            if frame.tof is not None and not tof_valid.any():
                self.counts["all_invalid_tof"] += 1
            t["validity"] = (time.perf_counter() - t0) * 1e3
            learned = pred = inf_labels = uncertain = None
            if cfg.use_learned:
                if frame.rgb is None:
                    raise InputError("use_learned: the frame has no rgb image")
                inf = self.backend.infer(frame.rgb)
                inf_labels = inf.labels
                t["inference"] = inf.seconds * 1e3
                t0 = time.perf_counter()
                pred = resize_prediction(inf.depth, tof_w.shape)
                est = self.calibrator.update(tof_w, pred, tof_valid, frame.stamp_s)
                if est.scale is None:
                    self.counts["no_scale"] += 1
                learned = apply_scale(pred, est, inf.kind)
                if cfg.safeguards.uncertainty_ratio is not None:
                    uncertain = uncertain_pixels(cfg.safeguards, inf.log_b, pred,
                                                 self.counts)
                t["calibration"] = (time.perf_counter() - t0) * 1e3
            t0 = time.perf_counter()
            fused, source = fuse(tof_w, valid, learned, cfg.validity.d_min, cfg.learned_max)
            t["fusion"] = (time.perf_counter() - t0) * 1e3
            if cfg.supervisor.enabled and learned is not None:
                doubt = self._evidence(learned, tof_w, tof_valid, source, uncertain, est)
            t0 = time.perf_counter()
            guard = cfg.safeguards
            need_labels = cfg.class_aware or (learned is not None and (
                guard.floor_labels or guard.glass_contact or guard.glass_keep))
            labels_w = self._labels(frame, inf_labels, tof_w.shape) if need_labels else None
            projector = self._projector_for(frame, tof_w.shape, k)
            if guard.glass_contact and learned is not None:
                if labels_w is None:   # the rule needs to know the glass: counted, skipped
                    self.counts["guard_glass_no_labels"] = \
                        self.counts.get("guard_glass_no_labels", 0) + 1
                else:
                    fused, source = self._glass_contact(labels_w, fused, source, projector)
            learned_px = source == SOURCE_LEARNED
            drop = pixel_drops(guard, learned_px, source == SOURCE_TOF, fused, labels_w,
                               self.counts, uncertain)
            depth_in = fused if drop is None else np.where(drop, np.float32(0.0), fused)
            # the floor-plane test: a learned point lower than r * (camera height) may be a
            # floor pixel whose depth came out a fraction r short
            raised = None if guard.floor_margin is None or learned is None else (
                learned_px, self._floor_margin(learned, tof_w, tof_valid, projector,
                                               frame.stamp_s)
                * float(np.asarray(frame.T_base_camera)[2, 3]))
            classes_w = None
            if cfg.class_aware:   # a detector's labels, where given, drive the inflation
                classes_w = labels_w if frame.class_labels is None else cv2.resize(
                    np.asarray(frame.class_labels, np.uint8), (tof_w.shape[1], tof_w.shape[0]),
                    interpolation=cv2.INTER_NEAREST)
            elif guard.glass_keep and learned is not None and labels_w is not None:
                # only the glass class travels with the points: its marks are kept
                classes_w = np.where(labels_w == GLASS, np.uint8(GLASS), np.uint8(NO_CLASS))
            cloud, (cloud_src, cloud_cls), cloud_pix = projector.points_with(
                depth_in, source, classes_w, with_index=True, raised=raised)
            if raised is not None:
                self.counts["guard_floor_margin"] = \
                    self.counts.get("guard_floor_margin", 0) + projector.raised_dropped
            stride = k
            t["backprojection"] = (time.perf_counter() - t0) * 1e3
            if cfg.full_resolution and k > 1:
                # the fused image at the depth grid's own resolution, for publishing
                valid_full, _ = valid_mask(tof, conf, cfg.validity)
                if not cfg.use_tof:
                    valid_full = np.zeros(full_shape, bool)
                learned_full = None if learned is None else apply_scale(
                    resize_prediction(inf.depth, full_shape), est, inf.kind)
                fused, source = fuse(tof, valid_full, learned_full, cfg.validity.d_min,
                                     cfg.learned_max)
        t0 = time.perf_counter()
        obs = []
        c, s = math.cos(yaw), math.sin(yaw)
        if want_depth:
            world = np.stack([x + c * cloud[:, 0] - s * cloud[:, 1],
                              y + s * cloud[:, 0] + c * cloud[:, 1]], 1)
            cam = np.asarray(frame.T_base_camera)[:3, 3]
            origin = np.array([x + c * cam[0] - s * cam[1], y + s * cam[0] + c * cam[1]])
            self.costmap.update_origin(x, y)   # compact() maps points to this window's cells
            depth_obs, pending_cells = self._depth_observations(origin, world, cloud_src,
                                                                cloud_cls)
            obs += depth_obs
        if cfg.use_lidar:
            if frame.scan is None or frame.lidar is None:
                self.counts["no_scan"] += 1
            else:
                L = frame.lidar
                Tl = np.asarray(L.T_base_lidar)
                lx, ly = Tl[0, 3], Tl[1, 3]
                pose = (x + c * lx - s * ly, y + s * lx + c * ly, yaw + _yaw_of(Tl))
                obs.append(self.costmap.scan_observation(
                    np.asarray(frame.scan, np.float32), L.angle_min, L.angle_increment,
                    L.range_min, L.range_max, pose))
        self.costmap.update((x, y), obs, yaw)
        costs = self.costmap.costs()
        clouds = None
        if want_depth:
            clouds = observation_clouds(cloud, world, cloud_src, cloud_cls, origin,
                                        self.costmap, self.persistence, cfg.depth_clearing)
            self.counts["cloud_under_footprint"] = \
                self.counts.get("cloud_under_footprint", 0) + clouds.under_footprint
        t["costmap"] = (time.perf_counter() - t0) * 1e3
        limit = self.supervisor.update(doubt.get("disagreement"), doubt.get("uncertain"),
                                       doubt.get("health")) if doubt else 1.0
        return StepResult(frame.stamp_s, est, fused, source, cloud, cloud_src, costs,
                          tuple(self.costmap.origin_xy), t, coverage,
                          {**self.counts, **self.costmap.stats}, cloud_pix, stride,
                          pending_cells, limit, doubt,
                          *(() if clouds is None else (clouds.marking, clouds.clearing,
                                                       clouds.kept)))

    def _evidence(self, learned: np.ndarray, tof: np.ndarray, tof_valid: np.ndarray,
                  source: np.ndarray, uncertain: np.ndarray | None,
                  est: ScaleEstimate | None) -> dict[str, Any]:
        """What the supervisor weighs (:mod:`.supervisor`): learned depth against the ToF's
        own valid pixels, the uncertainty head's share of the fill, the scale's health."""
        sup = self.cfg.supervisor
        fill = source == SOURCE_LEARNED
        n_fill = int(np.count_nonzero(fill))
        unsure = None if uncertain is None or not n_fill else \
            float(np.count_nonzero(uncertain & fill)) / n_fill
        return {"disagreement": disagreement(learned, tof, tof_valid, sup.tolerance,
                                             sup.min_pixels),
                "uncertain": unsure, "health": None if est is None else est.health}

    def _depth_observations(self, origin: np.ndarray, world: np.ndarray,
                            src: np.ndarray | None, cls: np.ndarray | None
                            ) -> tuple[list[Observation], np.ndarray | None]:
        """The depth cloud as costmap observations, compacted to one point per ray end cell
        (:meth:`RollingCostmap.compact`), and the cells whose learned points wait.

        With persistence the points are compacted per source, so every cell that learned
        points hit has a learned representative; the history (updated every frame, with
        points or without) then decides which learned cells mark: those that do not yet
        only clear their rays."""
        cm, clearing = self.costmap, self.cfg.depth_clearing
        if self.persistence is None:
            if not len(world):
                return [], None
            pts, pcls = cm.compact(origin, world, cls) if cls is not None else \
                (cm.compact(origin, world), None)
            return [Observation(origin, pts, np.ones(len(pts), bool), True, clearing, pcls,
                                SENSOR_DEPTH)], \
                None
        # one key per (class, source): class 0..5 or none (7), source 1 ToF / 2 learned
        n = len(world)
        klass = np.full(n, 7, np.uint8) if cls is None else \
            np.where(cls == NO_CLASS, 7, cls).astype(np.uint8)
        code = (klass << 2) | (np.zeros(0, np.uint8) if src is None else src.astype(np.uint8))
        pts, code = cm.compact(origin, world, code) if n else (world, code)
        learned = (code & 3) == SOURCE_LEARNED
        rows, cols, inside = cm.world_to_cell(pts[learned])
        ok = self.persistence.filter(cm.origin_cell, rows, cols, inside)
        mark = np.ones(len(pts), bool)
        mark[learned] = ok
        self.counts["guard_pending"] = self.counts.get("guard_pending", 0) + int((~ok).sum())
        # every point clears its ray (one pass over all of them), the persistent ones mark
        out = []
        if clearing and len(pts):
            out.append(Observation(origin, pts, np.ones(len(pts), bool), False, True,
                                   sensor=SENSOR_DEPTH))
        if mark.any():
            k = code[mark] >> 2
            pcls = None if cls is None else np.where(k == 7, NO_CLASS, k).astype(np.uint8)
            out.append(Observation(origin, pts[mark], np.ones(int(mark.sum()), bool), True,
                                   False, pcls, SENSOR_DEPTH))
        wait = inside & ~ok
        if not wait.any():
            return out, None
        pending = np.zeros(cm.layer.shape, bool)
        pending[rows[wait], cols[wait]] = True
        return out, pending

    def _floor_margin(self, learned: np.ndarray, tof: np.ndarray, tof_valid: np.ndarray,
                      projector: BackProjector, stamp: float) -> float:
        """The floor-plane test's relative margin: ``safeguards.floor_margin``, or measured
        on the ToF's own floor (``floor_from_tof``, :class:`FloorMargin`)."""
        guard = self.cfg.safeguards
        if not guard.floor_from_tof:
            return float(guard.floor_margin)
        heights = (projector.dirs_z * tof.reshape(-1) + projector.origin[2]).reshape(tof.shape)
        margin = self.floor.update(learned, tof, tof_valid, heights, stamp)
        self.counts["floor_margin_mm"] = int(round(margin * 1000))
        return margin

    def _glass_contact(self, labels: np.ndarray, fused: np.ndarray, source: np.ndarray,
                       projector: BackProjector) -> tuple[np.ndarray, np.ndarray]:
        """Glass pixels without a valid ToF return take the depth of their pane's floor
        line (:func:`~distill.runtime.safeguards.glass_contact_depth`) as learned depth."""
        if self._ground is None or self._ground[0] is not projector:
            self._ground = (projector, GroundRays(projector.dirs, projector.origin,
                                                  projector.shape))
        # learned depth is used below learned_max: a pane's foot or point that far or
        # farther keeps what it had
        got = glass_contact_depth(labels, self._ground[1], source != SOURCE_TOF,
                                  self.cfg.learned_max, self.cfg.safeguards.glass_span)
        if got is None:
            return fused, source
        depth, mask = got
        n = int(np.count_nonzero(mask))
        self.counts["guard_glass_contact"] = self.counts.get("guard_glass_contact", 0) + n
        if n:   # fuse() made both arrays for this frame: filled in place
            np.copyto(fused, depth, where=mask)
            np.copyto(source, np.uint8(SOURCE_LEARNED), where=mask)
        return fused, source

    def _labels(self, frame: RuntimeFrame, model_labels: np.ndarray | None,
                shape: tuple[int, int]) -> np.ndarray | None:
        """Class ids on the working grid: the model's segmentation, else the frame's (the
        frame's first with ``frame_labels_first``)."""
        first, second = (frame.labels, model_labels) if self.frame_labels_first else \
            (model_labels, frame.labels)
        lab = first if first is not None else second
        if lab is None:
            self.counts["no_labels"] = self.counts.get("no_labels", 0) + 1
            return None
        who = "labels_model" if lab is model_labels else "labels_frame"
        self.counts[who] = self.counts.get(who, 0) + 1   # where the labels came from
        return cv2.resize(np.asarray(lab, np.uint8), (shape[1], shape[0]),
                          interpolation=cv2.INTER_NEAREST)

    @staticmethod
    def _grid_shape(frame: RuntimeFrame) -> tuple[int, int]:
        if frame.tof is not None:
            return tuple(np.asarray(frame.tof).shape[:2])
        if frame.rgb is not None:
            return tuple(frame.rgb.shape[:2])
        raise InputError("a depth configuration needs a ToF image or an rgb image")
