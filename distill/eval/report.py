"""The ablation report: the paper's two tables from the phases' evaluation results.

Reads ``runs/<experiment>/<phase>/eval/<role>/metrics.json`` (and ``teacher/eval/...``) and
writes ``report.md``, ``report.json`` (stable keys: ``phases.<phase>.eval.<role>`` with the
depth metrics, the near-range band and mIoU) and plots: ``report_metrics.png`` (every
table column per phase) and ``report_near_range.png``; the worst-frame error maps of each
phase stay in its eval folders and are linked from the report.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from distill.eval.evaluate import WORST_BARS, WORST_CAPTION, WORST_HEADER, band_name

TEACHER = "teacher"


def _load(folder: Path) -> dict[str, Any]:
    out = {}
    if folder.is_dir():
        for f in sorted(folder.glob("*/metrics.json")):
            out[f.parent.name] = json.loads(f.read_text())
    return out


def _cell(v: float | None, metric: str) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    if metric in ("miou", "delta1", "delta2", "delta3", "rel10"):
        return f"{100 * v:.1f}%"
    if metric in ("rmse", "mae"):
        return f"{v:.3f} m"
    return f"{v:.3f}"


def collect(graph: Any, steps: list[Any], experiment_dir: Path) -> dict[str, Any]:
    """``report.json``: per phase its recipe, summary, checkpoint and results per role."""
    band = band_name(graph.report.get("near_range", {}).get("band", [0.3, 1.0]))
    phases = {}
    for s in steps:
        evals = _load(s.run_dir / "eval")
        phases[s.phase.name] = {
            "recipe": s.phase.recipe, "summary": s.cfg.get("summary"), "after": s.phase.after,
            "fingerprint": s.fingerprint, "run_dir": str(s.run_dir),
            "eval": {role: _slim(r, band) for role, r in evals.items()}}
    teacher = _load(experiment_dir / TEACHER / "eval")
    return {"experiment": experiment_dir.name, "graph": str(graph.path),
            "scale": str(steps[0].cfg.scale.name) if steps else None, "band": band,
            "phases": phases,
            "teacher": {role: _slim(r, band) for role, r in teacher.items()} or None}


def _slim(res: dict[str, Any], band: str) -> dict[str, Any]:
    keep = ("abs_rel", "rmse", "mae", "delta1", "silog", "images", "skipped")
    return {"depth": {k: res["depth"].get(k) for k in keep},
            "near_range": {k: res["bands"].get(band, {}).get(k) for k in keep},
            "miou": (res.get("seg") or {}).get("miou"), "frames": res.get("frames")}


def _rows(rep: dict[str, Any], names: list[str]) -> list[tuple[str, str, dict[str, Any]]]:
    rows = []
    for n in names:
        if n in rep["phases"]:
            p = rep["phases"][n]
            rows.append((n.upper(), p.get("summary") or p["recipe"], p["eval"]))
    return rows


def _value(ev: dict[str, Any], role: str, metric: str, near: bool = False) -> float | None:
    r = ev.get(role)
    if not r:
        return None
    if metric == "miou":
        return r["miou"]
    return r["near_range" if near else "depth"].get(metric)


def markdown(rep: dict[str, Any], graph: Any) -> str:
    main = graph.report.get("main", {})
    groups = main.get("phase_groups") or {"Phases": list(rep["phases"])}
    columns = main.get("columns") or [["General RMSE", "general", "rmse"]]
    lines = [f"# Ablation report: {rep['experiment']} (scale {rep['scale']})", "",
             "## Student distillation ablation", "",
             "| | Design decision | " + " | ".join(c[0] for c in columns) + " |",
             "|---|---|" + "---:|" * len(columns)]
    for title, names in groups.items():
        lines.append(f"| *{title}* | |" + " |" * len(columns))
        for name, summary, ev in _rows(rep, list(names)):
            lines.append(f"| {name} | {summary} | " + " | ".join(
                _cell(_value(ev, role, metric), metric) for _, role, metric in columns) + " |")
    if rep["teacher"]:
        lines.append("| Teacher | teacher labels, ToF-aligned per frame | " + " | ".join(
            _cell(_value(rep["teacher"], role, metric), metric)
            for _, role, metric in columns) + " |")
    near = graph.report.get("near_range", {})
    role = near.get("role", "corridor")
    metrics = ("rmse", "mae", "abs_rel", "delta1")
    lines += ["", f"## Near-range depth accuracy ({rep['band']} m, role {role})", "",
              "| Model | RMSE | MAE | AbsRel | delta < 1.25 | images |",
              "|---|---:|---:|---:|---:|---:|"]
    entries = []
    if rep["teacher"]:
        entries.append(("Teacher", rep["teacher"]))
    for name, summary, ev in _rows(rep, list(near.get("phases") or rep["phases"])):
        entries.append((f"{summary} ({name})", ev))
    for label, ev in entries:
        r = ev.get(role)
        imgs = r["near_range"].get("images") if r else None
        lines.append(f"| {label} | " + " | ".join(
            _cell(_value(ev, role, m, near=True), m) for m in metrics) + f" | {imgs or '-'} |")
    lines += ["", "Per phase and role: `<phase>/eval/<role>/metrics.md` and "
              "`worst_frames.png` (error maps of the worst frames).", "",
              "![metrics per phase](report_metrics.png)", "",
              "![near range](report_near_range.png)", ""]
    return "\n".join(lines)


# axis labels of the report's metrics (what the number is, in which unit)
UNITS = {"rmse": "RMSE (m)", "mae": "MAE (m)", "abs_rel": "AbsRel (fraction)",
         "delta1": "delta1 (fraction within 1.25x)", "rel10": "within 10 % (fraction)",
         "miou": "mIoU (fraction)", "sq_rel": "SqRel (m)"}


def _bars(ax: Any, labels: list[str], vals: list[float | None], colour: str,
          teacher: float | None, ylabel: str, title: str) -> Any:
    """One metric over the phases: labelled bars (n/a where a phase has no value), the
    teacher as a dashed line, units on the axis, ticks that do not collide."""
    xs = range(len(labels))
    ax.bar(xs, [v if v is not None else 0.0 for v in vals], color=colour)
    known = [v for v in vals if v is not None] + ([teacher] if teacher is not None else [])
    top = max(known) if known else 1.0
    for x, v in zip(xs, vals, strict=True):
        ax.annotate("n/a" if v is None else f"{v:.3g}", (x, v or 0.0), ha="center",
                    va="bottom", fontsize=6, xytext=(0, 2), textcoords="offset points")
    line = None
    if teacher is not None:
        line = ax.axhline(teacher, color="#c44e52", ls="--", lw=1)
    if ylabel.startswith("delta1") and known:   # near 1 for every phase: show the spread
        ax.set_ylim(max(0.0, min(known) - 0.1), 1.02)
    else:
        ax.set_ylim(0, top * 1.18 if top > 0 else 1.0)
    ax.set_xticks(list(xs), labels, rotation=45, ha="right", fontsize=7)
    ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(axis="y", labelsize=7)
    ax.set_title(title, fontsize=9)
    return line


def plots(rep: dict[str, Any], graph: Any, out: Path) -> None:
    """report_metrics.png (the main table's columns per phase) and report_near_range.png
    (the near-range band on its role): units on the axes, the teacher's value as a dashed
    line named in one legend outside the panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(rep["phases"])
    labels = [n.upper() for n in names]
    columns = graph.report.get("main", {}).get("columns") or [["General RMSE", "general", "rmse"]]
    fig, axes = plt.subplots(1, len(columns), figsize=(3.2 * len(columns), 3.4), squeeze=False)
    line = None
    for ax, (title, role, metric) in zip(axes[0], columns, strict=True):
        vals = [_value(rep["phases"][n]["eval"], role, metric) for n in names]
        teacher = _value(rep["teacher"], role, metric) if rep["teacher"] else None
        line = _bars(ax, labels, vals, "#4878a8", teacher, UNITS.get(metric, metric),
                     title) or line
    if line is not None:
        fig.legend([line], ["teacher"], loc="upper right", fontsize=7, frameon=False)
    fig.suptitle("Students per ablation phase (validation split of each role)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(out / "report_metrics.png", dpi=110)
    plt.close(fig)
    near = graph.report.get("near_range", {})
    role = near.get("role", "corridor")
    show = [n for n in (near.get("phases") or names) if n in rep["phases"]]
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.4))
    line = None
    for ax, m in zip(axes, ("rmse", "mae", "abs_rel", "delta1"), strict=True):
        vals = [_value(rep["phases"][n]["eval"], role, m, near=True) for n in show]
        teacher = _value(rep["teacher"], role, m, near=True) if rep["teacher"] else None
        line = _bars(ax, [n.upper() for n in show], vals, "#55a868", teacher,
                     UNITS.get(m, m), f"{m}, {rep['band']} m") or line
    if line is not None:
        fig.legend([line], ["teacher"], loc="upper right", fontsize=7, frameon=False)
    fig.suptitle(f"Near-range depth on {role} (pixels with truth in {rep['band']} m)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    fig.savefig(out / "report_near_range.png", dpi=110)
    plt.close(fig)


def error_maps(rep: dict[str, Any], graph: Any, steps: list[Any], out: Path) -> bool:
    """``report_error_maps.png``: the worst frame on the near-range role of each near-range
    phase (RGB | truth | prediction | error, the first row of its ``worst_frames.png``)."""
    import cv2
    import numpy as np

    near = graph.report.get("near_range", {})
    role = near.get("role", "corridor")
    height = {s.phase.name: int(s.cfg.dataset.size[0]) for s in steps}
    rows = []
    for name in near.get("phases") or list(rep["phases"]):
        if name not in rep["phases"]:
            continue
        png = Path(rep["phases"][name]["run_dir"]) / "eval" / role / "worst_frames.png"
        img = cv2.imread(str(png)) if png.is_file() else None
        if img is None:
            continue
        # worst_frames.png: column headers, then the first row's caption and images; its
        # colour bars are its last rows
        top = WORST_HEADER + WORST_CAPTION + height[name]
        row = np.concatenate([img[:top], img[-WORST_BARS:]], 0) \
            if img.shape[0] > top + WORST_BARS else img
        label = np.zeros((16, row.shape[1], 3), np.uint8)
        cv2.putText(label, name.upper(), (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(np.concatenate([label, row], 0))
    if not rows:
        return False
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows]
    cv2.imwrite(str(out / "report_error_maps.png"), np.concatenate(rows, 0))
    return True


def write_report(graph: Any, steps: list[Any], experiment_dir: Path) -> Path:
    experiment_dir.mkdir(parents=True, exist_ok=True)
    rep = collect(graph, steps, experiment_dir)
    (experiment_dir / "report.json").write_text(json.dumps(rep, indent=2, default=str))
    text = markdown(rep, graph)
    plots(rep, graph, experiment_dir)
    if error_maps(rep, graph, steps, experiment_dir):
        text += ("\n![worst near-range frames: RGB, truth, prediction, error]"
                 "(report_error_maps.png)\n")
    (experiment_dir / "report.md").write_text(text)
    print(text)
    return experiment_dir / "report.md"
