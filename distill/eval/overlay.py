"""The replay's picture (``costmap_overlay.png`` / ``.gif``): one costmap window per
configuration side by side, north up, its lethal cells coloured by the sources that explain
them, the truth it missed, the inflation, the robot and a legend.

Split off :mod:`distill.eval.replay` (which re-exports every name here) to keep each module
readable in one sitting; :func:`_cells` (lethal cells as lattice indices), which the replay's
metrics use too, lives here so that this module needs nothing from the replay.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from distill.runtime.costmap import LETHAL
from distill.runtime.pipeline import CONFIGS, FusionPipeline


def _cells(res_costmap: np.ndarray, origin_cell: tuple[int, int]) -> set[tuple[int, int]]:
    """Lethal cells as global (row, col) lattice indices (``origin_cell`` is (x, y) cells)."""
    r, c = np.nonzero(res_costmap == LETHAL)
    return set(zip((r + origin_cell[1]).tolist(), (c + origin_cell[0]).tolist(), strict=True))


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
