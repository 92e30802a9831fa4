"""One closed-loop episode: render, infer, build the costmap, plan with MPPI, move, check.

Every control step (``dt``) renders the camera (and the LiDAR, for configurations that use
it) at the robot's true pose, hands the frame to the depth source, runs the fusion runtime,
plans on its costmap and applies the command to the simulated robot. The footprint is
checked against the true geometry after each move.

An episode ends with:

* ``success``: the robot is within ``goal_tolerance`` of the goal;
* ``collision``: the footprint overlaps a true obstacle (counted, the episode stops);
* ``stuck``: no progress towards the goal for ``stuck_window_s`` even after
  ``max_recoveries`` recovery manoeuvres (back up for ``recovery_s``, forget the plan);
* ``timeout``: ``timeout_s`` of simulated time without any of the above.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distill.data.synthetic.world import SyntheticWorld
from distill.runtime.pipeline import FusionPipeline, LidarSpec, RuntimeFrame
from distill.sim.collision import clearance
from distill.sim.controller import Controller, MppiConfig
from distill.sim.robot import RobotConfig, step

OUTCOMES = ("success", "collision", "stuck", "timeout")


@dataclass
class EpisodeConfig:
    dt: float = 0.1                  # control period (s); the camera renders every step
    timeout_s: float = 60.0
    goal_tolerance: float = 0.25     # m
    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] | None = None   # None: the end of the scene's path
    pose_noise: tuple[float, float, float] = (0.1, 0.1, 0.15)   # std of x, y (m), yaw (rad)
    stuck_window_s: float = 4.0
    stuck_progress: float = 0.1      # m towards the goal within the window
    recovery_s: float = 1.0
    max_recoveries: int = 2
    robot_height: float = 0.5        # obstacles lower than this count for collisions

    def __post_init__(self) -> None:
        if not self.dt > 0 or not self.timeout_s > 0:
            raise ValueError(f"episode: dt and timeout_s must be > 0, got {self.dt}, "
                             f"{self.timeout_s}")
        self.start = tuple(float(v) for v in self.start)
        self.pose_noise = tuple(float(v) for v in self.pose_noise)
        if self.goal is not None:
            self.goal = tuple(float(v) for v in self.goal)


@dataclass
class EpisodeResult:
    source: str
    seed: int
    outcome: str
    time_s: float                    # simulated time at the end
    path_m: float                    # distance driven
    collisions: int
    recoveries: int
    min_clearance_m: float           # closest the footprint came to a true obstacle
    start_pose: tuple[float, float, float]
    trajectory: np.ndarray           # (N, 3) x, y, yaw per step
    ms: dict[str, float]             # mean wall time per step: render, inference, runtime, mppi
    steps: int
    frames: list[np.ndarray] = field(default_factory=list)   # top views (when recorded)

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def summary(self) -> dict[str, Any]:
        return {"source": self.source, "seed": self.seed, "outcome": self.outcome,
                "time_s": round(self.time_s, 3), "path_m": round(self.path_m, 4),
                "collisions": self.collisions, "recoveries": self.recoveries,
                "min_clearance_m": round(self.min_clearance_m, 4),
                "start_pose": [round(v, 4) for v in self.start_pose], "steps": self.steps,
                "ms_per_step": {k: round(v, 3) for k, v in self.ms.items()}}


def start_pose(cfg: EpisodeConfig, seed: int) -> tuple[float, float, float]:
    """The noisy start of episode ``seed`` (the same for every depth source)."""
    rng = np.random.default_rng([int(seed), 2718])
    sx, sy, syaw = cfg.pose_noise
    return (cfg.start[0] + float(rng.normal(0, sx)), cfg.start[1] + float(rng.normal(0, sy)),
            float(rng.normal(0, syaw)))


def run_episode(world: SyntheticWorld, source: Any, pipeline: FusionPipeline,
                robot: RobotConfig, mppi: MppiConfig, cfg: EpisodeConfig, seed: int,
                record: Any = None) -> EpisodeResult:
    """Drive from the noisy start to the goal; ``record(state, result, controller, world)``
    (optional) returns a top-view image per step for the animation."""
    path = np.asarray(world.scene.path, np.float64)
    goal = np.asarray(cfg.goal if cfg.goal is not None else path[-1], np.float64)
    pose = start_pose(cfg, seed)
    state = np.array([*pose, 0.0, 0.0])
    ctrl = Controller(robot, mppi, cfg.dt, tuple(goal), path, seed=seed)
    lid = world.lidar
    spec = LidarSpec(lid.angle_min, lid.angle_increment, lid.range_min, lid.range_max,
                     lid.T_base_lidar)
    person_clear = world.cfg.person_clearance
    traj, frames = [state[:3].copy()], []
    ms = {"render": 0.0, "inference": 0.0, "runtime": 0.0, "mppi": 0.0}
    path_m, recoveries, k = 0.0, 0, 0
    min_clear = clearance(world.scene, 0.0, state[:2], robot.radius, cfg.robot_height,
                          person_clear)
    outcome = "timeout"
    progress = [(0.0, float(np.linalg.norm(goal - state[:2])))]
    recovering_until = -1.0
    n_steps = int(math.ceil(cfg.timeout_s / cfg.dt))
    for k in range(n_steps):
        t = k * cfg.dt
        if np.linalg.norm(goal - state[:2]) <= cfg.goal_tolerance:
            outcome = "success"
            break
        t0 = time.perf_counter()
        f = world.render(k, t, tuple(state[:3]))
        ms["render"] += time.perf_counter() - t0
        source.feed(f)
        res = pipeline.step(RuntimeFrame(t, tuple(state[:3]), world.camera.K,
                                         world.T_base_camera, f.rgb, f.tof.depth, f.tof.conf,
                                         f.scan, spec, f.seg))
        infer_ms = res.timings_ms.get("inference", 0.0)
        ms["inference"] += infer_ms * 1e-3
        ms["runtime"] += sum(res.timings_ms.values()) * 1e-3 - infer_ms * 1e-3
        ctrl.set_costmap(res.costmap, res.costmap_origin, pipeline.cfg.costmap.resolution)
        t0 = time.perf_counter()
        if t < recovering_until:
            u = np.array([robot.v_min, 0.0])
        else:
            u = ctrl.command(state)
        ms["mppi"] += time.perf_counter() - t0
        if record is not None:
            frames.append(record(state, res, ctrl, world, goal))
        new = step(state, u, cfg.dt, robot)
        path_m += float(np.hypot(*(new[:2] - state[:2])))
        state = new
        traj.append(state[:3].copy())
        c = clearance(world.scene, t + cfg.dt, state[:2], robot.radius, cfg.robot_height,
                      person_clear)
        min_clear = min(min_clear, c)
        if c < 0:
            outcome = "collision"
            k += 1
            break
        # stuck: too little progress towards the goal over the window
        d_goal = float(np.linalg.norm(goal - state[:2]))
        progress.append((t + cfg.dt, d_goal))
        old = [d for tt, d in progress if tt <= t + cfg.dt - cfg.stuck_window_s]
        if old and t >= recovering_until and old[-1] - d_goal < cfg.stuck_progress:
            if recoveries >= cfg.max_recoveries:
                outcome = "stuck"
                k += 1
                break
            recoveries += 1
            recovering_until = t + cfg.dt + cfg.recovery_s
            ctrl.reset()
            progress = [(t + cfg.dt, d_goal)]
    else:
        k = n_steps
        if np.linalg.norm(goal - state[:2]) <= cfg.goal_tolerance:
            outcome = "success"
    steps = max(k, 1)
    return EpisodeResult(source.name, int(seed), outcome, k * cfg.dt, path_m,
                         int(outcome == "collision"), recoveries, float(min_clear), pose,
                         np.asarray(traj), {n: v / steps * 1e3 for n, v in ms.items()}, k,
                         frames)
