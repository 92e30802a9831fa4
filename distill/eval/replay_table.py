"""The replay's summary arithmetic and text tables: the per-frame metric lists of one
configuration reduced to its summary (``metrics.json``; the metrics are described in
:mod:`distill.eval.replay`), the table of one replay (``table.md``) and of several sequences
side by side (``side_by_side.md``).

Split off :mod:`distill.eval.replay` (which re-exports every name here) to keep each module
readable in one sitting.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from distill.eval.truth import CAUSES, CLASS_KEYS, PERSISTED_ORIGINS, SOURCES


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
