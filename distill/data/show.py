"""``distill data show``: a contact sheet PNG of frames of a frame store.

One row per frame, one panel per modality: RGB, ToF depth (invalid pixels magenta: 0, or
beyond the hybrid config's ``d_max`` = the paper's 5 m; the title gives that invalid share,
:func:`distill.data.depth.invalid_fraction`), confidence, ground truth, raw teacher output
(normalised per frame), the teacher aligned to metric (scale in the title), the hybrid-target
source map, the segmentation, and the LiDAR scan seen from above. Depth panels share one
fixed colour scale (0..max_depth metres) shown in the colour bar at the bottom, next to the
class and source legends. Modalities a store lacks are left out. Rendering uses matplotlib's
Agg canvas directly (no pyplot, no global backend state).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf

from distill.config import ConfigError, to_dataclass
from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.core.errors import InputError
from distill.data import colorize as cz
from distill.data.depth import invalid_fraction
from distill.data.framestore import (
    Frame,
    FrameRef,
    FrameStore,
    FrameStoreError,
    Lidar,
    StoreMeta,
)

log = logging.getLogger(__name__)

_TITLE_FONT = 6.5
_PAD = 0.06          # inches around each panel
_TITLE_H = 0.32      # inches above each panel for a two-line title
_FOOTER_H = 0.78     # inches at the bottom for colour bars and legends
_TICKS_L, _TICKS_B = 0.2, 0.12  # inches left of / below (and right of) the LiDAR top view
_NO_RETURN_ALPHA = 0.18


# --------------------------------------------------------------------------- frame selection


def select_frames(store: FrameStore, frame: Any = None, count: int = 4,
                  split: str | None = None) -> list[FrameRef]:
    """The frames to show.

    ``frame`` is None (``count`` evenly spaced frames of the store or split), ``"seq/index"``,
    a bare ``index`` (the frame with that index in whichever sequence holds it; ambiguous
    across sequences is an error), or a list of those. A frame that does not exist raises
    FrameStoreError listing the sequences and their index ranges.
    """
    if frame is None or frame == "":
        pool = store.frames(split)
        if not pool:
            raise FrameStoreError(f"{store.root}: no frames to show"
                                  + (f" in split '{split}'" if split else ""))
        if count < 1:
            raise InputError(f"count must be at least 1, got {count}")
        if count >= len(pool):
            return pool
        picks = np.unique(np.rint(np.linspace(0, len(pool) - 1, count)).astype(int))
        return [pool[i] for i in picks]
    specs = list(frame) if isinstance(frame, list | tuple | ListConfig) else [frame]
    if not specs:
        raise InputError("frame: the list of frames is empty")
    return [_resolve(store, spec) for spec in specs]


def _resolve(store: FrameStore, spec: Any) -> FrameRef:
    text = str(spec).strip()
    seq, _, idx_text = text.rpartition("/")
    try:
        index = int(idx_text)
    except ValueError:
        raise FrameStoreError(f"frame {text!r}: expected seq/index or index; "
                              f"{_valid_frames(store)}") from None
    if seq:
        if seq not in store.sequences or not _has_index(store, seq, index):
            raise FrameStoreError(f"frame {text!r} is not in {store.root}; "
                                  f"{_valid_frames(store)}")
        return FrameRef(seq, index)
    holders = [s for s in store.sequences if _has_index(store, s, index)]
    if not holders:
        raise FrameStoreError(f"frame {text!r} is not in {store.root}; {_valid_frames(store)}")
    if len(holders) > 1:
        raise FrameStoreError(f"frame {text!r} is ambiguous: sequences {holders} all hold index "
                              f"{index}; write frame=<seq>/{index}")
    return FrameRef(holders[0], index)


def _has_index(store: FrameStore, seq: str, index: int) -> bool:
    return any(fi.index == index for fi in store.frame_infos(seq))


def _valid_frames(store: FrameStore) -> str:
    parts = []
    for seq in store.sequences:
        idx = [fi.index for fi in store.frame_infos(seq)]
        parts.append(f"{seq}: {min(idx)}..{max(idx)} ({len(idx)} frames)" if idx
                     else f"{seq}: no frames")
    return "valid sequences and frame indices: " + "; ".join(parts)


# --------------------------------------------------------------------------- panels


@dataclass
class _Panel:
    title: str
    image: np.ndarray | None = None               # (H, W, 3) uint8 RGB
    scan: np.ndarray | None = None                # LiDAR ranges for the top view
    labels: bool = False                          # a palette image (no blending)


def sheet_columns(meta: StoreMeta) -> list[str]:
    """The panel columns a store's modalities allow, left to right."""
    mods = set(meta.modalities)
    cols = ["rgb"]
    cols += [m for m in ("tof", "conf", "gt") if m in mods]
    if "teacher" in mods:
        cols += ["teacher_raw", "teacher_metric"]
    if "tof" in mods or "gt" in mods:
        cols.append("source")   # the hybrid target is anchored on ToF, else on truth
    if "seg" in mods:
        cols.append("seg")
    if "scan" in mods and meta.lidar is not None:
        cols.append("lidar")
    return cols


def _frame_panels(fr: Frame, meta: StoreMeta, cols: list[str], max_depth: float,
                  hybrid_cfg: Any) -> dict[str, _Panel]:
    panels: dict[str, _Panel] = {}
    pose = "" if fr.pose is None else (f"\nx {fr.pose[0]:.2f} y {fr.pose[1]:.2f} "
                                       f"yaw {np.degrees(fr.pose[2]):.0f}°")
    panels["rgb"] = _Panel(f"{fr.ref}  RGB{pose}", fr.rgb)
    if fr.tof is not None:
        # the paper's rule: ToF d = 0 or d > d_max (5 m) is invalid, in the share and in colour
        d_max = hybrid_cfg.d_max
        panels["tof"] = _Panel(f"ToF depth\n{100 * invalid_fraction(fr.tof, d_max):.1f}% "
                               f"invalid (0 or > {d_max:g} m)",
                               cz.colorize_depth(fr.tof, max_depth, max_valid=d_max))
    if fr.conf is not None:
        panels["conf"] = _Panel(f"confidence\nmean {float(np.mean(fr.conf)):.2f}",
                                cz.colorize_confidence(fr.conf))
    if fr.gt is not None:
        no_truth = 100 * invalid_fraction(fr.gt, max_range=np.inf)
        panels["gt"] = _Panel(f"ground truth\n{no_truth:.1f}% no truth",
                              cz.colorize_depth(fr.gt, max_depth))
    if fr.teacher is not None:
        norm, lo, hi = cz.normalize_per_frame(fr.teacher)
        panels["teacher_raw"] = _Panel(f"teacher raw ({meta.teacher_kind})\n"
                                       f"p2 {lo:.3g} .. p98 {hi:.3g}", cz.colorize_unitless(norm))
    if "source" in cols or "teacher_metric" in cols:
        panels.update(_hybrid_panels(fr, meta, max_depth, hybrid_cfg))
    if fr.seg is not None:
        ign = 100 * float(np.mean(fr.seg == IGNORE_INDEX))
        panels["seg"] = _Panel(f"segmentation\n{ign:.1f}% ignore", cz.colorize_labels(fr.seg),
                               labels=True)
    if fr.scan is not None and meta.lidar is not None:
        panels["lidar"] = _Panel("LiDAR top view", scan=fr.scan)
    return panels


def _hybrid_panels(fr: Frame, meta: StoreMeta, max_depth: float,
                   hybrid_cfg: Any) -> dict[str, _Panel]:
    """Teacher aligned to metric and the hybrid-target source map (``distill.data.hybrid``)."""
    from distill.data import hybrid

    target, align = hybrid.build_target(fr, meta.teacher_kind, hybrid_cfg)
    out: dict[str, _Panel] = {}
    if align is not None:
        if align.rule == "skip_teacher":
            line2 = f"not used: {align.reason}"
        else:
            line2 = f"scale {align.scale:.4g}"
            if align.kind == "relative_disparity":
                line2 += f" shift {align.shift:.3g}"
            if not align.ok:
                line2 += f" ({align.reason})"
        out["teacher_metric"] = _Panel(f"teacher -> metric [{align.rule}]\n{line2}",
                                       cz.colorize_depth(align.metric, max_depth))
    source = np.asarray(target.source)
    measured = "ToF" if fr.tof is not None else "truth"   # truth stands in without ToF
    names = {hybrid.SOURCE_NONE: "none", hybrid.SOURCE_TOF: measured,
             hybrid.SOURCE_TEACHER: "teacher"}
    shares = "  ".join(f"{names[c]} {100 * float(np.mean(source == c)):.0f}%"
                       for c in (hybrid.SOURCE_TOF, hybrid.SOURCE_TEACHER, hybrid.SOURCE_NONE))
    out["source"] = _Panel(f"target source\n{shares}", cz.colorize_source(source),
                           labels=True)
    return out


# --------------------------------------------------------------------------- drawing


def _draw_image(ax, panel: _Panel) -> None:
    # antialiased: a thin band of invalid pixels stays visible when a large frame is shrunk
    # (nearest sampling could drop it); label maps keep exact palette colours.
    interp = "nearest" if panel.labels else "antialiased"
    ax.imshow(panel.image, interpolation=interp)
    ax.set_xticks([])
    ax.set_yticks([])


def scan_points(ranges: np.ndarray, lidar: Lidar) -> tuple[np.ndarray, np.ndarray, int]:
    """A scan in the robot base frame (x, y metres): (hits (N, 2), no-return ends (M, 2), bad).

    Hits are finite ranges inside [range_min, range_max]; +inf beams (REP-117 no return) end
    at range_max; NaN, -inf and out-of-range values are counted as bad.
    """
    r = np.asarray(ranges, np.float64)
    a = lidar.angles.astype(np.float64)
    if r.shape != a.shape:
        raise InputError(f"scan has {r.size} ranges, the lidar block describes {a.size} beams")
    with np.errstate(invalid="ignore"):
        hit = np.isfinite(r) & (r >= lidar.range_min) & (r <= lidar.range_max)
    no_return = np.isposinf(r)
    R, t = lidar.T_base_lidar[:3, :3], lidar.T_base_lidar[:3, 3]

    def to_base(rng: np.ndarray, ang: np.ndarray) -> np.ndarray:
        p = np.stack([rng * np.cos(ang), rng * np.sin(ang), np.zeros_like(rng)], axis=1)
        return (p @ R.T + t)[:, :2]

    ends = to_base(np.full(int(no_return.sum()), lidar.range_max), a[no_return])
    return to_base(r[hit], a[hit]), ends, int(r.size - hit.sum() - no_return.sum())


def _draw_scan(ax, panel: _Panel, meta: StoreMeta, extent: float | None) -> None:
    """Top view in the robot base frame: x forward (up), y left (left), grid in metres."""
    from matplotlib.collections import LineCollection
    from matplotlib.ticker import MaxNLocator

    lidar = meta.lidar
    pts, ends, n_bad = scan_points(panel.scan, lidar)
    origin = lidar.T_base_lidar[:2, 3]
    if len(ends):
        segs = np.stack([np.broadcast_to(origin, ends.shape), ends], axis=1)
        ax.add_collection(LineCollection(segs[..., ::-1], colors="0.45", linewidths=0.4,
                                         alpha=_NO_RETURN_ALPHA))
    if extent is None:
        far = float(np.max(np.hypot(pts[:, 0], pts[:, 1]))) if len(pts) else lidar.range_max
        extent = min(lidar.range_max, max(1.0, 1.15 * far))
    _draw_camera_fov(ax, meta, extent)
    ax.scatter(pts[:, 1], pts[:, 0], s=2.5, c="crimson", linewidths=0, zorder=3)
    ax.plot([0.0], [0.0], marker="^", ms=4, color="black", zorder=4)
    ax.set_xlim(extent, -extent)   # +y (left of the robot) on the left
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.grid(True, linewidth=0.3, alpha=0.6)
    ax.tick_params(labelsize=5, length=1.5, pad=1)
    ax.set_xlabel("y, left (m)", fontsize=5, labelpad=0.5)
    ax.set_ylabel("x, forward (m)", fontsize=5, labelpad=0.5)
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 5, 10]))
    panel.title = (f"LiDAR top view [m]\n{len(pts)} hits  {len(ends)} no return"
                   + (f"  {n_bad} invalid" if n_bad else ""))


def fov_rays(cam) -> np.ndarray:
    """(2, 3) optical-frame rays through the left and right image *edges* (z = 1).

    Pixel centres are at integer u, so the edges are u = -0.5 and u = width - 0.5.
    """
    return np.array([[(-0.5 - cam.cx) / cam.fx, 0.0, 1.0],
                     [(cam.width - 0.5 - cam.cx) / cam.fx, 0.0, 1.0]])


def _draw_camera_fov(ax, meta: StoreMeta, extent: float) -> None:
    """Dashed lines for the camera's horizontal field of view, to relate image and scan."""
    cam, T = meta.camera, meta.T_base_camera
    if np.linalg.norm(T[:2, 2]) < 0.5:
        return   # optical axis more than 60 degrees off the floor plane: nothing useful to draw
    rays = fov_rays(cam)
    d = (rays @ T[:3, :3].T)[:, :2]
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    ends = T[:2, 3] + d / norm * 2.0 * extent
    for end in ends:
        ax.plot([T[1, 3], end[1]], [T[0, 3], end[0]], ls="--", lw=0.5, color="tab:blue",
                alpha=0.7, zorder=2)


def _footer(fig, cols: list[str], width_in: float, max_depth: float, d_max: float) -> None:
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize
    from matplotlib.patches import Patch

    H = fig.get_size_inches()[1]
    x = 0.25
    bar_y, bar_h = 0.42 / H, 0.11 / H
    if any(c in cols for c in ("tof", "gt", "teacher_metric")):
        cax = fig.add_axes((x / width_in, bar_y, 2.4 / width_in, bar_h))
        sm = ScalarMappable(Normalize(0.0, max_depth), ListedColormap(cz.TURBO_LUT / 255.0))
        cb = fig.colorbar(sm, cax=cax, orientation="horizontal")
        # magenta: no depth (0 / NaN) in every depth panel, and ToF beyond d_max (the paper
        # counts ToF d > 5 m as invalid, so the ToF panel marks it too)
        label = "depth [m]   magenta = invalid: no depth"
        label += f", or ToF > {d_max:g} m" if "tof" in cols else ""
        cb.set_label(label, fontsize=_TITLE_FONT, labelpad=1)
        cb.ax.tick_params(labelsize=5.5, length=2, pad=1)
        x += 2.7
    if "conf" in cols:
        cax = fig.add_axes((x / width_in, bar_y, 1.3 / width_in, bar_h))
        sm = ScalarMappable(Normalize(0.0, 1.0), ListedColormap(cz.VIRIDIS_LUT / 255.0))
        cb = fig.colorbar(sm, cax=cax, orientation="horizontal")
        cb.set_label("confidence", fontsize=_TITLE_FONT, labelpad=1)
        cb.ax.tick_params(labelsize=5.5, length=2, pad=1)
        x += 1.6
    legend_kw = dict(loc="lower left", fontsize=_TITLE_FONT, frameon=False, handlelength=1.0,
                     handleheight=0.9, columnspacing=0.8, borderaxespad=0.1, labelspacing=0.2)
    if "seg" in cols:
        handles = [Patch(color=c / 255.0, label=n) for c, n in zip(cz.CLASS_PALETTE, CLASSES,
                                                                   strict=True)]
        handles.append(Patch(color=np.array(cz.IGNORE_COLOR) / 255.0, label="ignore"))
        fig.legend(handles=handles, ncol=4, title="classes", title_fontsize=_TITLE_FONT,
                   bbox_to_anchor=(x / width_in, 0.04 / H), **legend_kw)
        x += 2.5
    if "source" in cols:
        handles = [Patch(color=c / 255.0, label=n) for c, n in zip(cz.SOURCE_PALETTE,
                                                                   cz.SOURCE_NAMES, strict=True)]
        fig.legend(handles=handles, ncol=3, title="target source", title_fontsize=_TITLE_FONT,
                   bbox_to_anchor=(x / width_in, 0.04 / H), **legend_kw)
        x += 2.2
    if "teacher_raw" in cols:
        cax = fig.add_axes((x / width_in, bar_y, 1.3 / width_in, bar_h))
        sm = ScalarMappable(Normalize(0.0, 1.0), ListedColormap(cz.INFERNO_LUT / 255.0))
        cb = fig.colorbar(sm, cax=cax, orientation="horizontal", ticks=[0.0, 1.0])
        cb.ax.set_xticklabels(["p2", "p98"])
        cb.set_label("teacher raw (unitless,\nper frame)", fontsize=_TITLE_FONT, labelpad=1)
        cb.ax.tick_params(labelsize=5.5, length=2, pad=1)
        x += 1.6
    if "lidar" in cols:
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], ls="none", marker="o", ms=2.5, color="crimson",
                          label="LiDAR return"),
                   Line2D([], [], color="0.45", lw=0.8, label="no return (to range max)"),
                   Line2D([], [], ls="none", marker="^", ms=4, color="black", label="robot"),
                   Line2D([], [], ls="--", lw=0.6, color="tab:blue", label="camera view")]
        fig.legend(handles=handles, ncol=2, title="LiDAR top view", title_fontsize=_TITLE_FONT,
                   bbox_to_anchor=(x / width_in, 0.04 / H), **legend_kw)


def footer_width(cols: list[str]) -> float:
    """Inches the footer needs for the colour bars and legends of these columns."""
    w = 0.25
    w += 2.7 if any(c in cols for c in ("tof", "gt", "teacher_metric")) else 0.0
    w += 1.6 if "conf" in cols else 0.0
    w += 2.5 if "seg" in cols else 0.0
    w += 2.2 if "source" in cols else 0.0
    w += 1.6 if "teacher_raw" in cols else 0.0
    w += 2.6 if "lidar" in cols else 0.0
    return w


def contact_sheet(store: FrameStore | str | os.PathLike, refs: Sequence[FrameRef],
                  out_path: str | os.PathLike, *, max_depth: float = cz.DEFAULT_MAX_DEPTH,
                  hybrid_cfg: Any = None, panel_height: float = 1.6, dpi: int = 100,
                  lidar_extent: float | None = None) -> Path:
    """Render frames ``refs`` of ``store`` into a contact sheet PNG; returns its path.

    ``hybrid_cfg`` is a :class:`distill.data.hybrid.HybridConfig` (None: its defaults; its
    ``d_max`` is also the ToF validity limit of the ToF panel); ``lidar_extent`` is the
    half-width of the top view in metres (None: the farthest return of the frames shown, one
    range for every row).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from distill.data.hybrid import HybridConfig

    hybrid_cfg = hybrid_cfg if hybrid_cfg is not None else HybridConfig()

    if not isinstance(store, FrameStore):
        store = FrameStore(store)
    if not refs:
        raise InputError("contact_sheet: no frames given")
    if not max_depth > 0:
        raise InputError(f"max_depth must be positive, got {max_depth}")
    meta = store.meta
    cols = sheet_columns(meta)
    frames = [store.read(ref) for ref in refs]
    if lidar_extent is None and meta.lidar is not None:
        # one range for every row, so the top views compare: the farthest return shown
        far = [float(np.max(np.hypot(p[:, 0], p[:, 1]))) for p in
               (scan_points(f.scan, meta.lidar)[0] for f in frames if f.scan is not None)
               if len(p)]
        lidar_extent = min(meta.lidar.range_max, max(1.0, 1.15 * max(far))) if far else \
            meta.lidar.range_max

    img_w = panel_height * meta.camera.width / meta.camera.height
    scan_side = panel_height - _TICKS_B    # the top view is square, its tick labels outside
    col_w = [(scan_side + _TICKS_L + _TICKS_B if c == "lidar" else img_w) + 2 * _PAD
             for c in cols]
    row_h = panel_height + _TITLE_H + 2 * _PAD
    width = max(sum(col_w), footer_width(cols))
    height = len(frames) * row_h + _FOOTER_H
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    for r, fr in enumerate(frames):
        panels = _frame_panels(fr, meta, cols, max_depth, hybrid_cfg)
        bottom = _FOOTER_H + (len(frames) - 1 - r) * row_h + _PAD
        left = 0.0
        for c, w in zip(cols, col_w, strict=True):
            if c == "lidar":
                rect = ((left + _PAD + _TICKS_L) / width, (bottom + _TICKS_B) / height,
                        scan_side / width, scan_side / height)
            else:
                rect = ((left + _PAD) / width, bottom / height, (w - 2 * _PAD) / width,
                        panel_height / height)
            left += w
            ax = fig.add_axes(rect)
            panel = panels.get(c)
            if panel is None:
                ax.set_axis_off()
                ax.text(0.5, 0.5, f"{c}: n/a", ha="center", va="center", fontsize=_TITLE_FONT,
                        transform=ax.transAxes)
                continue
            if panel.scan is not None:
                _draw_scan(ax, panel, meta, lidar_extent)
            else:
                _draw_image(ax, panel)
            ax.set_title(panel.title, fontsize=_TITLE_FONT, pad=2, linespacing=1.1)
    _footer(fig, cols, width, max_depth, hybrid_cfg.d_max)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("wb") as f:
        fig.canvas.print_png(f)
    os.replace(tmp, out)
    return out


# --------------------------------------------------------------------------- command


def run(cfg: DictConfig) -> int:
    """``distill data show store=<dir> [frame=seq/index|index|[...]] [out=...]``."""
    if OmegaConf.is_missing(cfg, "store") or not cfg.store:
        raise ConfigError("show: store=<frame store folder> is required")
    store = FrameStore(cfg.store)
    refs = select_frames(store, cfg.get("frame"), int(cfg.count), cfg.get("split"))
    out = Path(cfg.out) if cfg.get("out") else store.root / "contact_sheet.png"
    from distill.data.hybrid import HybridConfig

    hybrid_cfg = to_dataclass(HybridConfig, cfg.get("hybrid"), "show.hybrid")
    if store.has("scan") and store.meta.lidar is None:
        log.warning(f"{store.root / 'dataset.yaml'} has scans but no lidar block (beam angles): "
              f"the LiDAR panel is left out")
    path = contact_sheet(store, refs, out, max_depth=float(cfg.max_depth),
                         hybrid_cfg=hybrid_cfg, panel_height=float(cfg.panel_height),
                         dpi=int(cfg.dpi), lidar_extent=cfg.get("lidar_extent"))
    print(f"contact sheet of {len(refs)} frame(s) ({', '.join(str(r) for r in refs)}) "
          f"of {store.root}:\n{path}")
    return 0
