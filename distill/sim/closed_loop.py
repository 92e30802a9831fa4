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

    return {"episodes": len(episodes), "success": len(ok),
            "ttg_s": stat([e.time_s for e in ok]), "path_m": stat([e.path_m for e in ok]),
            "collisions": int(sum(e.collisions for e in episodes)),
            "recoveries": int(sum(e.recoveries for e in episodes)),
            "failures": {k: sum(e.outcome == k for e in episodes) for k in OUTCOMES
                         if k != "success" and any(e.outcome == k for e in episodes)},
            "min_clearance_m": float(min(e.min_clearance_m for e in episodes)),
            "ms_per_step": {k: float(np.mean([e.ms[k] for e in episodes]))
                            for k in episodes[0].ms}}


def table(summary: dict[str, dict[str, Any]]) -> str:
    def pm(s: dict[str, float] | None, fmt: str) -> str:
        return "-" if s is None else f"{s['mean']:{fmt}} +- {s['std']:{fmt}}"

    lines = ["| Depth source | Success | TTG (s) | Collisions | Path (m) | Failures |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, s in summary.items():
        fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "-"
        lines.append(f"| {SOURCE_NAMES.get(name, name)} | {s['success']}/{s['episodes']} | "
                     f"{pm(s['ttg_s'], '.1f')} | {s['collisions']} | {pm(s['path_m'], '.2f')} | "
                     f"{fails} |")
    return "\n".join(lines)


def build_world(cfg: Any, seed: int) -> SyntheticWorld:
    """The scene of ``cfg.scene`` with the rig of conf/synth.yaml plus ``cfg.rig``."""
    synth = compose("synth", [f"scene={cfg.scene.name}", "out=sim"])
    OmegaConf.set_struct(synth, False)   # world_config checks the fields and names bad ones
    merged = OmegaConf.merge(synth, {"scene": cfg.scene, "rig": cfg.get("rig") or {}})
    return SyntheticWorld(world_config(merged), seed=seed)


def run_all(cfg: Any, progress: bool = True) -> dict[str, Any]:
    """Every episode of every source; returns sim.json's content (and writes the outputs).

    MPPI's small tensors run on one torch thread (faster than several here, and the same
    rollouts on every machine whatever its core count); the setting is restored after."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run_all(cfg, progress)
    finally:
        torch.set_num_threads(threads)


def _run_all(cfg: Any, progress: bool) -> dict[str, Any]:
    robot = to_dataclass(RobotConfig, OmegaConf.to_container(cfg.robot), "sim.robot")
    mppi = to_dataclass(MppiConfig, OmegaConf.to_container(cfg.mppi), "sim.mppi")
    ep = to_dataclass(EpisodeConfig, OmegaConf.to_container(cfg.episode), "sim.episode")
    sources = [str(s) for s in cfg.sources]
    if not sources:
        raise InputError("sim.sources is empty: give e.g. sources=[gt,student]")
    pcfg = pipeline_config(str(cfg.config), robot.radius, runtime_base(cfg, "sim"))
    seeds = [int(cfg.seed_offset) + i for i in range(int(cfg.seeds))]
    if not seeds:
        raise InputError(f"sim.seeds must be >= 1, got {cfg.seeds}")
    # named after what it holds, so runs of other sources, configurations or seeds stay
    out = Path(str(cfg.out)) if cfg.get("out") else Path("runs") / "sim" / (
        f"{cfg.scene.name}_{cfg.config}_{'+'.join(sources)}_seeds{seeds[0]}-{seeds[-1]}")
    gif_source = str(cfg.gif_source) if cfg.get("gif_source") else sources[0]
    gif_seed = int(cfg.gif_seed) if cfg.get("gif_seed") is not None else seeds[0]
    if cfg.get("gif") and (gif_source not in sources or gif_seed not in seeds):
        raise InputError(f"gif_source={gif_source} / gif_seed={gif_seed}: not among the "
                         f"sources {sources} and seeds {seeds}")
    worlds = {seeds[0]: build_world(cfg, seeds[0])}
    kind = worlds[seeds[0]].cfg.teacher.kind
    recorder = None
    if cfg.get("record"):
        from distill.sim.record import EpisodeRecorder

        recorder = EpisodeRecorder(str(cfg.record), worlds[seeds[0]], ep.dt,
                                   float(cfg.get("record_val_fraction", 0.1)),
                                   bool(cfg.get("record_overwrite", False)),
                                   f", sources {sources}, seeds {seeds[0]}..{seeds[-1]}")
    depth = {s: DepthSource(s, cfg.get("bundle"), kind) for s in sources}
    episodes: dict[str, list[EpisodeResult]] = {s: [] for s in sources}
    frames: list[np.ndarray] = []
    every = int(cfg.get("gif_every") or 1)
    log.info(f"sim: {len(sources) * len(seeds)} episodes ({', '.join(sources)} x seeds "
             f"{seeds[0]}..{seeds[-1]}) in {cfg.scene.name} under {cfg.config}, up to "
             f"{ep.timeout_s:.0f} s simulated each; out {out}")
    bar = tqdm(total=len(sources) * len(seeds), desc="episodes", unit="episode",
               disable=not progress)
    for seed in seeds:
        world = worlds.pop(seed) if seed in worlds else build_world(cfg, seed)
        for s in sources:
            src = depth[s]
            record = TopView(robot.radius, pcfg.costmap.resolution, robot_height=ep.robot_height) \
                if cfg.get("gif") and s == gif_source and seed == gif_seed else None
            if recorder is not None:
                recorder.begin(f"{s}_seed{seed:04d}")

            def on_frame(k, f, s=s, seed=seed):
                if recorder is not None:
                    recorder.add(k, f)
                if k % 10 == 0:   # the bar moves within an episode too
                    bar.set_postfix_str(f"{s} seed {seed}: {k * ep.dt:.0f} s simulated")
            res = run_episode(world, src, FusionPipeline(pcfg, src.backend), robot, mppi, ep,
                              seed, record, every, on_frame)
            if recorder is not None:
                recorder.end(world)
            if record is not None:
                title = (f"{SOURCE_NAMES.get(s, s)}, seed {seed}: {res.outcome} after "
                         f"{res.time_s:.1f} s ({cfg.config}, {cfg.scene.name})")
                frames = TopView.caption(res.frames, title, ep.dt * every)
                res.frames = []
            episodes[s].append(res)
            bar.update(1)
            bar.set_postfix_str(f"{s} seed {seed}: {res.outcome} in {res.time_s:.1f} s")
    bar.close()
    if recorder is not None:
        recorder.close()
    summary = {s: summarise(e) for s, e in episodes.items()}
    result = {"scene": OmegaConf.to_container(cfg.scene), "config": str(cfg.config),
              "seeds": seeds, "summary": summary,
              "record": None if recorder is None else {"store": str(recorder.root),
                                                       "frames": recorder.frames,
                                                       "episodes": len(recorder.episodes)},
              "episodes": [e.summary() for es in episodes.values() for e in es]}
    out.mkdir(parents=True, exist_ok=True)
    (out / "sim.json").write_text(json.dumps(result, indent=2))
    (out / "table.md").write_text(table(summary) + "\n")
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
