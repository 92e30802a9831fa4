"""Runtime speed and scale accuracy, measured in one run on one CPU thread.

1. Per frame at 640x576 ToF with a 240x320 prediction (synthetic glass corridor): validity,
   calibration, fusion, back-projection, costmap update and inflation, network inference
   excluded, against a straightforward NumPy version of the same steps on the same working
   grid of every k-th pixel (median over every valid pixel, rays rebuilt each frame with
   full-array temporaries, every point's ray rasterised) — the same inputs, the same costmap.
2. Inflation on a 400 x 400 grid with 5 % obstacles: OpenCV's exact distance transform
   against SciPy's ``distance_transform_edt`` and a vectorised wavefront reading the same
   Nav2 cost table (medians of 5 runs); SciPy's costs must be identical, the wavefront's
   differing cells are counted.
3. Scale accuracy against valid ToF coverage (40, 20, 5, 2, 1 %) for each calibration rule,
   on the simulated teacher's relative depth (its true scale known from the truth).

Usage: python benchmarks/bench_runtime.py [--frames 6]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from distill.config import compose  # noqa: E402
from distill.data.synthetic.world import SyntheticWorld, world_config  # noqa: E402
from distill.runtime.backend import Inference  # noqa: E402
from distill.runtime.backproject import auto_stride  # noqa: E402
from distill.runtime.calibrate import CalibrationConfig, fit_scale  # noqa: E402
from distill.runtime.costmap import (  # noqa: E402
    LETHAL,
    Observation,
    RollingCostmap,
    bresenham_rays,
    clip_to_window,
    clipped_steps,
    cost_table,
    inflation_costs,
)
from distill.runtime.pipeline import (  # noqa: E402
    FusionPipeline,
    LidarSpec,
    RuntimeFrame,
    named_config,
)


class Replay:
    """Serves precomputed predictions (depth, the segmentation head's labels and an
    uncertainty head's log_b, an expected error of 5 % of the depth, so the default's gate
    runs) so inference costs nothing here. log_b is made once per prediction, on its first
    frame (the timed loops leave the first pass out)."""

    def __init__(self):
        self.pred = None
        self.labels = None
        self._log_b: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def infer(self, rgb):
        hit = self._log_b.get(id(self.pred))
        if hit is None or hit[0] is not self.pred:
            hit = (self.pred, np.log(np.maximum(0.05 * self.pred, 1e-3)).astype(np.float32))
            self._log_b[id(self.pred)] = hit
        return Inference(self.pred, "metric_depth", self.labels, 0.0, hit[1])


def naive_clear(cm: RollingCostmap, o: Observation) -> None:
    """Clearing written plainly (Nav2's rules): every point's ray rasterised, no
    de-duplication, no table."""
    res = cm.config.resolution
    h, w = cm.layer.shape
    lo = cm.origin_xy
    x, y = clip_to_window(o.origin_xy, o.points_xy[:, 0], o.points_xy[:, 1], lo,
                          (lo[0] + w * res, lo[1] + h * res))
    orow, ocol, inside = cm.world_to_cell(o.origin_xy[None])
    if not inside[0]:
        return
    erow, ecol, ok = cm.world_to_cell(np.stack([x, y], 1))
    erow, ecol = erow[ok], ecol[ok]
    steps = clipped_steps(erow - orow[0], ecol - ocol[0],
                          int(np.ceil(cm.config.raytrace_max_range / res)))
    for i in range(0, len(erow), 4096):
        sl = slice(i, i + 4096)
        n = len(erow[sl])
        ray, rows, cols = bresenham_rays(np.full(n, orow[0]), np.full(n, ocol[0]), erow[sl],
                                         ecol[sl])
        k = np.arange(len(ray)) - np.searchsorted(ray, ray)   # step along each ray
        sel = k <= steps[sl][ray]
        cm.layer[rows[sel], cols[sel]] = 0


def naive_step(frame: RuntimeFrame, pred: np.ndarray, cm: RollingCostmap,
               cm_lidar: RollingCostmap) -> np.ndarray:
    """The same steps written plainly: the baseline of the speed ratio. Two plain layers,
    depth in ``cm`` and the scan in ``cm_lidar``, each cleared by its own rays (Nav2's two
    obstacle layers), combined by max and inflated; returns the costs."""
    # the same working grid as the pipeline: every k-th pixel
    k = auto_stride(frame.K, cm.config.resolution, cm.config.obstacle_max_range)
    tof = frame.tof[::k, ::k]
    valid = np.where((tof > 0.05) & (tof < 5.0) & (frame.conf[::k, ::k] >= 0.5), True, False)
    up = cv2.resize(pred, (tof.shape[1], tof.shape[0]), interpolation=cv2.INTER_LINEAR)
    ratio = np.where(valid & (up > 1e-3), tof / np.where(up > 1e-3, up, 1.0), np.nan)
    s = np.median(ratio[~np.isnan(ratio)])
    learned = s * up
    fused = np.where(valid, tof, np.where((learned > 0.05) & (learned < 10.0), learned, 0.0))
    h, w = tof.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    K = np.array(frame.K, np.float64)
    K[:2, :] /= k
    xyz1 = np.stack([(u - K[0, 2]) * fused / K[0, 0], (v - K[1, 2]) * fused / K[1, 1], fused,
                     np.ones_like(fused)], -1).reshape(-1, 4)
    base = xyz1 @ frame.T_base_camera.T
    keep = (fused.reshape(-1) > 0) & (base[:, 2] >= 0.05) & (base[:, 2] <= 2.0)
    pts = base[keep, :3]
    x, y, yaw = frame.pose
    c, sn = np.cos(yaw), np.sin(yaw)
    world = np.stack([x + c * pts[:, 0] - sn * pts[:, 1], y + sn * pts[:, 0] + c * pts[:, 1]], 1)
    cam = frame.T_base_camera[:3, 3]
    origin = np.array([x + c * cam[0] - sn * cam[1], y + sn * cam[0] + c * cam[1]])
    L = frame.lidar
    Tl = L.T_base_lidar
    scan = cm.scan_observation(frame.scan, L.angle_min, L.angle_increment, L.range_min,
                               L.range_max, (x + c * Tl[0, 3] - sn * Tl[1, 3],
                                             y + sn * Tl[0, 3] + c * Tl[1, 3], yaw))
    for layer, o in ((cm, Observation(origin, world, np.ones(len(world), bool))),
                     (cm_lidar, scan)):
        layer.update_origin(x, y)
        layer.robot_yaw = yaw
        naive_clear(layer, o)
        layer.mark(o.points_xy[o.hit], o.origin_xy)
        layer.clear_footprint()
    g = cm.config
    lethal = (cm.layer == LETHAL) | (cm_lidar.layer == LETHAL)
    return np.maximum(np.where(lethal, np.uint8(LETHAL), np.uint8(0)),
                      inflation_costs(lethal, g.resolution, g.inscribed_radius,
                                      g.inflation_radius, g.cost_scaling_factor))


def speed(frames: list[tuple[RuntimeFrame, np.ndarray, np.ndarray]]) -> None:
    """The default L+D (its default safeguards and what it publishes) against the plain
    NumPy version, plus the cost of the safeguards and of a full-resolution fused image."""
    from distill.runtime.safeguards import SafeguardConfig

    rep = Replay()
    cfg = named_config("L+D")
    pipe = FusionPipeline(cfg, rep)
    bare = FusionPipeline(replace(cfg, safeguards=SafeguardConfig.off()), rep)
    full = FusionPipeline(replace(cfg, full_resolution=True), rep)
    cm = RollingCostmap(pipe.cfg.costmap, frames[0][0].pose[:2])
    cm_lidar = RollingCostmap(pipe.cfg.costmap, frames[0][0].pose[:2])

    def timed(step) -> list[float]:
        """One loop per variant (as one pipeline runs on the robot): interleaving them
        would make each pay for the others' cache misses."""
        out = []
        for frame, pred, labels in frames * 3:
            rep.pred, rep.labels = pred, labels
            t0 = time.perf_counter()
            step(frame, pred)
            out.append(time.perf_counter() - t0)
        return out

    last: dict = {}
    stages: list[dict[str, float]] = []

    def step_default(frame, pred):
        last["res"] = pipe.step(frame)
        stages.append(last["res"].timings_ms)

    fast = timed(step_default)
    slow = timed(lambda frame, pred: last.update(naive=naive_step(frame, pred, cm, cm_lidar)))
    unguarded = timed(lambda frame, pred: last.update(bare=bare.step(frame)))
    with_image = timed(lambda frame, pred: full.step(frame))
    res = last["res"]
    n = len(frames)
    f, s = np.median(fast[n:]) * 1e3, np.median(slow[n:]) * 1e3
    print(f"per frame (640x576 ToF, 240x320 prediction and labels, 1 thread, inference "
          f"excluded), the default L+D with its safeguards and its published fused image: "
          f"pipeline {f:.2f} ms median, straightforward NumPy {s:.2f} ms -> {s / f:.1f}x "
          f"(targets: <= 3 ms, >= 4x)")
    keep = stages[n:]   # the first pass over the frames warms the caches
    print("  stages, median over the timed frames (ms): " + ", ".join(
        f"{k} {np.median([st.get(k, 0.0) for st in keep]):.2f}" for k in keep[-1]))
    print(f"  without the safeguards: {np.median(unguarded[n:]) * 1e3:.2f} ms; with the "
          f"fused image at full resolution as well (full_resolution=true): "
          f"{np.median(with_image[n:]) * 1e3:.2f} ms")
    # the straightforward version has no safeguards: it must agree with the pipeline
    # without them, cell for cell (the default's glass rule and filters change the cells on
    # purpose)
    bare_costs = last["bare"].costmap
    plain = last["naive"]
    same = bare_costs.shape == plain.shape and bool(np.array_equal(bare_costs, plain))
    print(f"  costmaps: pipeline without the safeguards and straightforward identical: {same} "
          f"({(bare_costs == LETHAL).sum()} lethal cells); the default "
          f"{(res.costmap == LETHAL).sum()}")


def wavefront_vectorised(lethal: np.ndarray, resolution: float, inscribed_radius: float,
                         inflation_radius: float, cost_scaling_factor: float) -> np.ndarray:
    """A vectorised Nav2-style wavefront: every cell holds its best source so far and offers it
    to its 8 neighbours, whole-grid NumPy passes until nothing improves (at most the inflation
    radius in cells, plus two); costs from the same Nav2 table. A baseline, not exact in
    general (a source's discrete Voronoi region need not be connected)."""
    lut, max_sq = cost_table(resolution, inscribed_radius, inflation_radius,
                             cost_scaling_factor)
    h, w = lethal.shape
    big = np.int64(1) << 40
    rr, cc = np.mgrid[0:h, 0:w]
    src_r, src_c = np.where(lethal, rr, -1), np.where(lethal, cc, -1)
    best = np.where(lethal, 0, big)
    for _ in range(int(np.ceil(np.sqrt(max_sq))) + 2):
        changed = False
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr == 0 and dc == 0:
                    continue
                nr, nc = np.roll(src_r, (dr, dc), (0, 1)), np.roll(src_c, (dr, dc), (0, 1))
                offered = nr >= 0
                if dr:   # np.roll wraps around: the row or column it brought in has no source
                    offered[0 if dr == 1 else -1, :] = False
                if dc:
                    offered[:, 0 if dc == 1 else -1] = False
                d = np.where(offered, (rr - nr) ** 2 + (cc - nc) ** 2, big)
                better = d < best
                if better.any():
                    changed = True
                    best = np.where(better, d, best)
                    src_r, src_c = np.where(better, nr, src_r), np.where(better, nc, src_c)
        if not changed:
            break
    return lut[np.minimum(best, max_sq + 1)]


def inflation() -> None:
    """Our inflation (OpenCV's exact distance transform, the Nav2 cost table) against SciPy's
    exact Euclidean distance transform and a vectorised wavefront reading the same table: the
    costs, and the ratio of their times (median of 5 runs each)."""
    from scipy import ndimage

    rng = np.random.default_rng(0)
    lethal = rng.random((400, 400)) < 0.05
    args = (0.05, 0.2, 0.55, 10.0)
    lut, max_sq = cost_table(*args)

    def scipy_costs() -> np.ndarray:
        d2 = ndimage.distance_transform_edt(~lethal) ** 2
        return lut[np.minimum(np.rint(d2), max_sq + 1).astype(np.intp)]

    def timed(f) -> tuple[float, np.ndarray]:
        times, out = [], None
        for _ in range(5):
            t0 = time.perf_counter()
            out = f()
            times.append(time.perf_counter() - t0)
        return float(np.median(times)), out

    t_edt, a = timed(lambda: inflation_costs(lethal, *args))
    t_scipy, b = timed(scipy_costs)
    t_wave, c = timed(lambda: wavefront_vectorised(lethal, *args))
    print(f"inflation 400x400, 5 % obstacles: OpenCV distance transform {t_edt * 1e3:.1f} ms, "
          f"SciPy distance_transform_edt with the same cost table {t_scipy * 1e3:.1f} ms -> "
          f"{t_scipy / t_edt:.1f}x; identical costs: {bool(np.array_equal(a, b))}; a "
          f"vectorised wavefront {t_wave * 1e3:.1f} ms -> {t_wave / t_edt:.1f}x, cells that "
          f"differ: {int((a != c).sum())}")


def scale_accuracy(world: SyntheticWorld, n: int) -> None:
    rng = np.random.default_rng(1)
    levels = (0.40, 0.20, 0.05, 0.02, 0.01)
    rules = ("median", "lsq", "robust")
    errs = {(r, c): [] for r in rules for c in levels}
    for i in range(n):
        f = world.frame(i * 5)
        raw = f.teacher                    # the simulated teacher: relative depth
        gt = f.gt
        ok = gt > 0
        truth = float(np.median(gt[ok] / raw[ok]))
        valid_tof = (f.tof.depth > 0.05) & (f.tof.depth < 5.0) & (f.tof.conf >= 0.5)
        idx = np.flatnonzero(valid_tof)
        for cov in levels:
            want = int(cov * valid_tof.size)
            if want > len(idx) or want < 16:
                continue
            m = np.zeros(valid_tof.size, bool)
            m[rng.choice(idx, want, replace=False)] = True
            m = m.reshape(valid_tof.shape)
            for r in rules:
                fit = fit_scale(f.tof.depth, raw, m, CalibrationConfig(rule=r,
                                                                      kind="relative_depth"))
                if fit is not None:
                    s, t, _ = fit
                    # compare the metric depth each rule gives at the median raw value
                    p = float(np.median(raw[ok]))
                    errs[(r, cov)].append(abs((s * p + t) / (truth * p) - 1))
    print("\nscale error against valid ToF coverage (synthetic corridor, simulated teacher): "
          "median |relative error| of the metric depth at the frame's median")
    print(f"{'rule':<10}" + "".join(f"{int(c * 100):>8}%" for c in levels))
    for r in rules:
        cells = []
        for c in levels:
            e = errs[(r, c)]
            cells.append(f"{np.median(e) * 100:>8.1f}%" if e else f"{'-':>9}")
        print(f"{r:<10}" + "".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = compose("synth", ["scene=glass_corridor", "out=x", "rig.width=640",
                            "rig.height=576", "rig.hfov_deg=75"])
    world = SyntheticWorld(world_config(cfg), seed=3)
    lid = world.lidar
    frames = []
    for i in range(args.frames):
        f = world.frame(i * 3)
        pred = cv2.resize(f.gt, (320, 240), interpolation=cv2.INTER_AREA)
        labels = cv2.resize(f.seg, (320, 240), interpolation=cv2.INTER_NEAREST)
        frames.append((RuntimeFrame(f.stamp_ns * 1e-9, f.pose, world.camera.K,
                                    world.T_base_camera, f.rgb, f.tof.depth, f.tof.conf,
                                    f.scan, LidarSpec(lid.angle_min, lid.angle_increment,
                                                      lid.range_min, lid.range_max,
                                                      lid.T_base_lidar)), pred, labels))
    speed(frames)
    inflation()
    corridor = SyntheticWorld(world_config(compose("synth", ["scene=corridor", "out=x"])),
                              seed=4)
    scale_accuracy(corridor, 2 * args.frames)


if __name__ == "__main__":
    main()
