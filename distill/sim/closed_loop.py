"""``distill sim``: N seeded episodes per depth source, the paper's closed-loop table.

For every source and seed one episode runs from the same noisy start (the seed sets it); the
summary per source is the success count, time to goal and path length (mean +- std over the
successful episodes, as the paper's table), collisions, and the failures by kind. Outputs:
``table.md``, ``sim.json`` (every episode and the summary) and ``episode.gif`` with
``episode.png`` (the top view of one episode).
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

from distill.config import compose, runtime_base, to_dataclass
from distill.core.errors import InputError
from distill.data.synthetic.world import SyntheticWorld, world_config
from distill.runtime.pipeline import FusionPipeline, PipelineConfig, named_config
from distill.sim.controller import MppiConfig
from distill.sim.episode import OUTCOMES, EpisodeConfig, EpisodeResult, run_episode
from distill.sim.planner import PlannerConfig
from distill.sim.robot import RobotConfig
from distill.sim.sources import DepthSource
from distill.sim.topview import TopView

log = logging.getLogger(__name__)

SOURCE_NAMES = {"gt": "Ground truth", "student": "Student (ONNX Runtime)",
                "teacher": "Simulated teacher", "blind": "Blind (no depth)"}


def pipeline_config(name: str, robot_radius: float,
                    base: PipelineConfig | None = None) -> PipelineConfig:
    """Named runtime configuration ``name`` (conf/runtime/; ``source``: the depth source
    alone, no LiDAR and no ToF pixels, the paper's closed loop) on top of ``base`` (the
    ``runtime.*``, ``safeguards.*`` and ``calibration.*`` settings). The costmap's inscribed
    and footprint radii are the robot's, as Nav2 derives them from the footprint, so MPPI's
    collision test (inscribed cost) covers the footprint; the inflation reaches at least as
    far."""
    cfg = named_config(name, base)
    cm = replace(cfg.costmap, inscribed_radius=robot_radius, footprint_radius=robot_radius,
                 inflation_radius=max(cfg.costmap.inflation_radius, robot_radius))
    return replace(cfg, costmap=cm)


def summarise(episodes: list[EpisodeResult]) -> dict[str, Any]:
    ok = [e for e in episodes if e.success]

    def stat(v: list[float]) -> dict[str, float] | None:
        return {"mean": float(np.mean(v)), "std": float(np.std(v))} if v else None

    causes: dict[str, int] = {}
    for e in episodes:
        if not e.success:
            key = f"{e.outcome}: {e.cause or 'unknown'}"
            causes[key] = causes.get(key, 0) + 1
    layouts = sorted({e.layout for e in episodes if e.layout is not None})
    return {"episodes": len(episodes), "success": len(ok),
            "ttg_s": stat([e.time_s for e in ok]), "path_m": stat([e.path_m for e in ok]),
            "collisions": int(sum(e.collisions for e in episodes)),
            "recoveries": int(sum(e.recoveries for e in episodes)),
            "failures": {k: sum(e.outcome == k for e in episodes) for k in OUTCOMES
                         if k != "success" and any(e.outcome == k for e in episodes)},
            "causes": dict(sorted(causes.items())),
            "by_layout": {str(lay): {"episodes": sum(e.layout == lay for e in episodes),
                                     "success": sum(e.layout == lay and e.success
                                                    for e in episodes),
                                     "collisions": sum(e.collisions for e in episodes
                                                       if e.layout == lay)}
                          for lay in layouts},
            "supervisor": {k: int(sum(e.supervisor.get(k, 0) for e in episodes))
                           for k in ("slowed", "stopped")},
            "label_source": ("truth" if any(e.label_source == "truth" for e in episodes)
                             else "model" if any(e.label_source == "model" for e in episodes)
                             else "none"),
            "min_clearance_m": float(min(e.min_clearance_m for e in episodes)),
            "ms_per_step": {k: float(np.mean([e.ms[k] for e in episodes]))
                            for k in episodes[0].ms}}


def _health(episodes: dict[tuple[str, str | None], list[EpisodeResult]],
            pcfgs: dict[str, PipelineConfig], summary: dict[str, Any], oracle: bool
            ) -> list[str]:
    """No silent zero (:mod:`distill.eval.health`) per row with learned depth, over its
    episodes: the counts into the row's summary (``learned_health``), one logged line
    where the source fused nothing in most frames or calibration rejected most."""
    from distill.eval.health import learned_health

    lines = []
    for (c, s), eps in episodes.items():
        if not pcfgs[c].use_learned:
            continue
        scale: dict[str, int] = {}
        for e in eps:
            for k, v in e.learned.items():
                if k not in ("frames", "without_learned"):
                    scale[k] = scale.get(k, 0) + int(v)
        name = row_name(c, s, oracle)
        counts, line = learned_health(name, sum(e.learned.get("frames", 0) for e in eps),
                                      sum(e.learned.get("without_learned", 0) for e in eps),
                                      scale, {}, pcfgs[c].calibration.eps)
        summary[name]["learned_health"] = counts
        if line:
            lines.append(line)
            log.warning(line)
    return lines


def row_name(config: str, source: str | None, oracle: bool = False) -> str:
    """A row of the table: the configuration and the depth source (none for a configuration
    without learned depth), e.g. ``L+D / gt``; ``(oracle labels)`` where the runtime got the
    world's labels."""
    return f"{config} / {source or 'no learned depth'}" + (" (oracle labels)" if oracle else "")


def _label(row: str) -> str:
    config, _, rest = row.partition(" / ")
    source, _, oracle = rest.partition(" (")
    return f"{config} | {SOURCE_NAMES.get(source, source)}" + (f" ({oracle}" if oracle else "")


def table(summary: dict[str, dict[str, Any]]) -> str:
    """The paper's columns per row, the failures with what the robot hit or stopped at,
    and (over several layouts) the successes per layout."""
    def pm(s: dict[str, float] | None, fmt: str) -> str:
        return "-" if s is None else f"{s['mean']:{fmt}} +- {s['std']:{fmt}}"

    lines = ["| Configuration | Depth source | Success | TTG (s) | Collisions | Path (m) | "
             "Failures (what it hit or stopped at) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, s in summary.items():
        fails = ", ".join(f"{k} {v}" for k, v in s["causes"].items()) or "-"
        lines.append(f"| {_label(name)} | {s['success']}/{s['episodes']} | "
                     f"{pm(s['ttg_s'], '.1f')} | {s['collisions']} | {pm(s['path_m'], '.2f')} | "
                     f"{fails} |")
    layouts = sorted({lay for s in summary.values() for lay in s["by_layout"]}, key=int)
    if len(layouts) > 1:
        lines += ["", "Success (collisions) per layout:", "",
                  "| Configuration | Depth source | " + " | ".join(f"layout {v}" for v in layouts)
                  + " |", "| --- | --- | " + " | ".join("---" for _ in layouts) + " |"]
        for name, s in summary.items():
            cells = []
            for v in layouts:
                b = s["by_layout"].get(v)
                cells.append("-" if b is None else
                             f"{b['success']}/{b['episodes']} ({b['collisions']})")
            lines.append(f"| {_label(name)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def build_world(cfg: Any, seed: int, layout: int | None = None) -> SyntheticWorld:
    """The scene of ``cfg.scene`` (with ``layout`` as its ``layout_seed`` when given) with the
    rig of conf/synth.yaml plus ``cfg.rig``."""
    synth = compose("synth", [f"scene={cfg.scene.name}", "out=sim"])
    OmegaConf.set_struct(synth, False)   # world_config checks the fields and names bad ones
    scene = cfg.scene if layout is None else OmegaConf.merge(cfg.scene,
                                                             {"layout_seed": int(layout)})
    merged = OmegaConf.merge(synth, {"scene": scene, "rig": cfg.get("rig") or {}})
    return SyntheticWorld(world_config(merged), seed=seed)


def run_all(cfg: Any, progress: bool = True) -> dict[str, Any]:
    """Every episode of every row; returns sim.json's content (and writes the outputs).

    MPPI's small tensors run on one torch thread (faster than several here, and the same
    rollouts on every machine whatever its core count); the setting is restored after."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run_all(cfg, progress)
    finally:
        torch.set_num_threads(threads)


def _names(value: Any, what: str) -> list[str]:
    names = [str(v) for v in value] if OmegaConf.is_list(value) or isinstance(value, list) \
        else [str(value)]
    if not names:
        raise InputError(f"sim.{what} is empty")
    return names


def _layouts(cfg: Any) -> list[int | None]:
    """``sim.layouts``: layout seeds of a scene that has them (null: the scene as
    configured)."""
    value = cfg.get("layouts")
    if value is None:
        return [None]
    if "layout_seed" not in cfg.scene:
        raise InputError(f"sim.layouts: scene {cfg.scene.name} has no layouts (a scene with "
                         f"scene.layout_seed has: scene=hazard_route)")
    try:
        out = [int(v) for v in (value if OmegaConf.is_list(value) else [value])]
    except (TypeError, ValueError):
        raise InputError(f"sim.layouts must be a list of integer layout seeds, got "
                         f"{value}") from None
    if not out:
        raise InputError("sim.layouts is empty: give e.g. layouts=[0,1,2] or null")
    return out


def _run_all(cfg: Any, progress: bool) -> dict[str, Any]:
    robot = to_dataclass(RobotConfig, OmegaConf.to_container(cfg.robot), "sim.robot")
    mppi = to_dataclass(MppiConfig, OmegaConf.to_container(cfg.mppi), "sim.mppi")
    ep = to_dataclass(EpisodeConfig, OmegaConf.to_container(cfg.episode), "sim.episode")
    planner = to_dataclass(PlannerConfig, OmegaConf.to_container(cfg.planner), "sim.planner")
    sources = _names(cfg.sources, "sources")
    configs = _names(cfg.config, "config")
    oracle = bool(cfg.get("oracle_labels", False))
    base = runtime_base(cfg, "sim")
    pcfgs = {c: pipeline_config(c, robot.radius, base) for c in configs}
    # one row per configuration and depth source; a configuration without learned depth
    # does not depend on the source and runs once
    rows = [(c, s) for c in configs for s in (sources if pcfgs[c].use_learned else [None])]
    seeds = [int(cfg.seed_offset) + i for i in range(int(cfg.seeds))]
    if not seeds:
        raise InputError(f"sim.seeds must be >= 1, got {cfg.seeds}")
    layouts = _layouts(cfg)
    lay_tag = "" if layouts == [None] else f"_layouts{'-'.join(str(v) for v in layouts)}"
    # named after what it holds, so runs of other sources, configurations or seeds stay
    out = Path(str(cfg.out)) if cfg.get("out") else Path("runs") / "sim" / (
        f"{cfg.scene.name}{lay_tag}_{'+'.join(configs) if len(configs) < 4 else 'configs'}_"
        f"{'+'.join(sources)}_seeds{seeds[0]}-{seeds[-1]}")
    gif_source = str(cfg.gif_source) if cfg.get("gif_source") else None
    gif_seed = int(cfg.gif_seed) if cfg.get("gif_seed") is not None else seeds[0]
    gif_rows = [r for r in rows if gif_source is None or r[1] in (gif_source, None)]
    if not cfg.get("gif_side_by_side"):   # one episode; else one panel per row
        gif_rows = [r for r in gif_rows if gif_source is None or r[1] == gif_source][:1]
    if cfg.get("gif") and (not gif_rows or gif_seed not in seeds):
        raise InputError(f"gif_source={gif_source} / gif_seed={gif_seed}: not among the "
                         f"sources {sources} and seeds {seeds}")
    worlds = {(layouts[0], seeds[0]): build_world(cfg, seeds[0], layouts[0])}
    kind = worlds[(layouts[0], seeds[0])].cfg.teacher.kind
    recorder = None
    if cfg.get("record"):
        from distill.sim.record import EpisodeRecorder

        recorder = EpisodeRecorder(str(cfg.record), worlds[(layouts[0], seeds[0])], ep.dt,
                                   float(cfg.get("record_val_fraction", 0.1)),
                                   bool(cfg.get("record_overwrite", False)),
                                   f", sources {sources}, seeds {seeds[0]}..{seeds[-1]}"
                                   + ("" if layouts == [None] else f", layouts {layouts}"))
    depth = {s: DepthSource(s, cfg.get("bundle"), kind) for s in sources
             if any(r[1] == s for r in rows)}
    episodes: dict[tuple[str, str | None], list[EpisodeResult]] = {r: [] for r in rows}
    panels: list[list[np.ndarray]] = []
    every = int(cfg.get("gif_every") or 1)
    n = len(rows) * len(seeds) * len(layouts)
    log.info(f"sim: {n} episodes ({', '.join(row_name(*r) for r in rows)} x seeds "
             f"{seeds[0]}..{seeds[-1]}" + ("" if layouts == [None] else f" x layouts {layouts}")
             + f") in {cfg.scene.name}, up to {ep.timeout_s:.0f} s simulated each; out {out}")
    bar = tqdm(total=n, desc="episodes", unit="episode", disable=not progress)
    for layout in layouts:
        for seed in seeds:
            world = worlds.pop((layout, seed), None) or build_world(cfg, seed, layout)
            for c, s in rows:
                src = depth[s] if s is not None else None
                name = s or "sensors"
                gif_here = cfg.get("gif") and (c, s) in gif_rows and seed == gif_seed and \
                    layout == layouts[0]
                record = TopView(robot.radius, pcfgs[c].costmap.resolution,
                                 robot_height=ep.robot_height) if gif_here else None
                tag = "" if layout is None else f"layout{layout:03d}_"
                if recorder is not None:
                    recorder.begin(f"{name}_{tag}seed{seed:04d}" if len(rows) == 1 else
                                   f"{c.replace('+', '')}_{name}_{tag}seed{seed:04d}")

                def on_frame(k, f, name=name, seed=seed):
                    if recorder is not None:
                        recorder.add(k, f)
                    if k % 10 == 0:   # the bar moves within an episode too
                        bar.set_postfix_str(f"{name} seed {seed}: {k * ep.dt:.0f} s simulated")
                res = run_episode(world, src or _NoDepth(), FusionPipeline(
                    pcfgs[c], None if src is None else src.backend, frame_labels_first=oracle),
                    robot, mppi, ep, seed,
                    record, every, on_frame, layout, oracle, planner)
                if recorder is not None:
                    recorder.end(world)
                if record is not None:
                    title = (f"{SOURCE_NAMES.get(name, name)}, seed {seed}: {res.outcome} "
                             f"after {res.time_s:.1f} s ({c}, {cfg.scene.name}"
                             + ("" if layout is None else f" layout {layout}") + ")")
                    panels.append(TopView.caption(res.frames, title, ep.dt * every))
                    res.frames = []
                episodes[(c, s)].append(res)
                bar.update(1)
                bar.set_postfix_str(f"{c} {name} seed {seed}: {res.outcome} in {res.time_s:.1f} s")
    bar.close()
    if recorder is not None:
        recorder.close()
    summary = {row_name(c, s, oracle): summarise(e) for (c, s), e in episodes.items()}
    warnings = _health(episodes, pcfgs, summary, oracle)
    result = {"scene": OmegaConf.to_container(cfg.scene), "configs": configs,
              "sources": sources, "seeds": seeds,
              "layouts": None if layouts == [None] else layouts,
              "oracle_labels": oracle, "summary": summary, "warnings": warnings,
              "record": None if recorder is None else {"store": str(recorder.root),
                                                       "frames": recorder.frames,
                                                       "episodes": len(recorder.episodes)},
              "episodes": [{"config": c, **e.summary()} for (c, _), es in episodes.items()
                           for e in es]}
    out.mkdir(parents=True, exist_ok=True)
    (out / "sim.json").write_text(json.dumps(result, indent=2))
    (out / "table.md").write_text(table(summary) + "\n")
    frames = side_by_side(panels)
    if frames:
        import cv2

        from distill.runtime.animation import save_gif

        # twice real time
        save_gif(frames, out / "episode.gif", max_frames=150,
                 duration_ms=max(20, int(ep.dt * every * 500)))
        cv2.imwrite(str(out / "episode.png"), cv2.cvtColor(frames[len(frames) // 2],
                                                           cv2.COLOR_RGB2BGR))
    result["out"] = str(out)
    return result


def side_by_side(panels: list[list[np.ndarray]]) -> list[np.ndarray]:
    """Episodes' top views next to each other, frame by frame; an episode that ended early
    holds its last picture."""
    panels = [p for p in panels if p]
    if len(panels) < 2:
        return panels[0] if panels else []
    n = max(len(p) for p in panels)
    return [np.hstack([p[min(i, len(p) - 1)] for p in panels]) for i in range(n)]


class _NoDepth:
    """The depth source of a configuration without learned depth (``L``, ``L+S``)."""

    name = "sensors"
    backend = None

    def feed(self, frame: Any) -> None:
        pass


def run(cfg: Any) -> int:
    result = run_all(cfg)
    print(table(result["summary"]))
    for name, s in result["summary"].items():
        print(f"time per control step, {name} (ms): "
              + ", ".join(f"{k} {v:.1f}" for k, v in s["ms_per_step"].items()))
    out = Path(result["out"])
    extra = f", {out / 'episode.gif'}" if (out / "episode.gif").is_file() else ""
    print(f"wrote {out / 'table.md'}, {out / 'sim.json'}{extra}")
    if result.get("record"):
        r = result["record"]
        print(f"recorded {r['frames']} frames of {r['episodes']} episodes as a frame store: "
              f"{r['store']} (train on it: distill train data={r['store']})")
    return 0
