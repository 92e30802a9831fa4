"""One closed-loop episode: render, infer, build the costmap, plan with MPPI, move, check.

Every control step (``dt``) renders the camera (and the LiDAR, for configurations that use
it) at the robot's true pose, hands the frame to the depth source, runs the fusion runtime,
plans on its costmap and applies the command to the simulated robot. The footprint is
checked against the true geometry after each move.

An episode ends with:

* ``success``: the robot is within ``goal_tolerance`` of the goal;
* ``collision``: the footprint overlaps a true obstacle (counted, the episode stops);
* ``stuck``: no progress towards the goal for ``stuck_window_s`` even after
  ``max_recoveries`` recovery manoeuvres (clear the costmap, as Nav2's recovery does, back
  up for ``recovery_s``, forget the plan and replan);
* ``timeout``: ``timeout_s`` of simulated time without any of the above.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distill.core.errors import InputError
from distill.data.synthetic.world import SyntheticWorld
from distill.runtime.pipeline import FusionPipeline, LidarSpec, RuntimeFrame
from distill.sim.collision import clearance, nearest_obstacle
from distill.sim.controller import Controller, MppiConfig
from distill.sim.planner import PlannerConfig, plan
from distill.sim.robot import RobotConfig, step

OUTCOMES = ("success", "collision", "stuck", "timeout")


@dataclass
class EpisodeConfig:
    dt: float = 0.1                  # control period (s); the camera renders every step
    timeout_s: float = 60.0
    goal_tolerance: float = 0.25     # m
    start: tuple[float, float] | None = None  # None: the start of the scene's path, heading
                                              # along its first segment
    goal: tuple[float, float] | None = None   # None: the end of the path (of a closed path:
                                              # its vertex farthest from the start)
    pose_noise: tuple[float, float, float] = (0.1, 0.1, 0.15)   # std of x, y (m), yaw (rad)
    stuck_window_s: float = 4.0
    stuck_progress: float = 0.1      # m towards the goal within the window
    recovery_s: float = 1.0
    max_recoveries: int = 2
    recovery_clears_costmap: bool = True   # Nav2's recovery: clear the costmap first (the
                                           # marks a person left behind), then back up
    robot_height: float = 0.5        # obstacles lower than this count for collisions

    def __post_init__(self) -> None:
        for k in ("dt", "timeout_s", "goal_tolerance", "stuck_window_s", "robot_height"):
            if not getattr(self, k) > 0:
                raise InputError(f"episode.{k} must be > 0, got {getattr(self, k)}")
        if not self.recovery_s >= 0 or int(self.max_recoveries) < 0:
            raise InputError(f"episode: recovery_s and max_recoveries must be >= 0, got "
                             f"{self.recovery_s}, {self.max_recoveries}")
        for k in ("start", "goal"):
            v = getattr(self, k)
            if v is not None:
                if len(v) != 2:
                    raise InputError(f"episode.{k} must be [x, y] or null, got {v}")
                setattr(self, k, tuple(float(x) for x in v))
        if len(self.pose_noise) != 3:
            raise InputError(f"episode.pose_noise must be [std x, std y, std yaw], got "
                             f"{self.pose_noise}")
        self.pose_noise = tuple(float(v) for v in self.pose_noise)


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
    cause: str | None = None         # what a failed episode hit or stopped at (glass, low
                                     # obstacle, board, pedestrian, wall, ...; collision.py)
    layout: int | None = None        # the scene's layout seed, where the scene has one
    supervisor: dict[str, int] = field(default_factory=dict)   # frames slowed / stopped
    label_source: str = "none"       # where the runtime's labels came from: model | truth | none
    learned: dict[str, int] = field(default_factory=dict)   # frames without a learned pixel
                                     # and the calibrator's counts (learned configurations)

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def summary(self) -> dict[str, Any]:
        return {"source": self.source, "seed": self.seed, "outcome": self.outcome,
                "time_s": round(self.time_s, 3), "path_m": round(self.path_m, 4),
                "collisions": self.collisions, "recoveries": self.recoveries,
                "min_clearance_m": round(self.min_clearance_m, 4),
                "start_pose": [round(v, 4) for v in self.start_pose], "steps": self.steps,
                "cause": self.cause, "layout": self.layout, "supervisor": self.supervisor,
                "label_source": self.label_source,
                "ms_per_step": {k: round(v, 3) for k, v in self.ms.items()}}


def route(path: np.ndarray, loop: bool, cfg: EpisodeConfig
          ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """(start xy, start heading, goal xy, the global path from start to goal).

    Defaults follow the scene's path: its first point, heading along its first segment, to
    its last point, or, for a closed path, to its vertex farthest from the start."""
    path = np.asarray(path, np.float64).reshape(-1, 2)
    start = path[0] if cfg.start is None else np.asarray(cfg.start, np.float64)
    if cfg.goal is not None:
        goal = np.asarray(cfg.goal, np.float64)
        glob = np.vstack([start, goal])
    elif loop:
        i = int(np.argmax(np.linalg.norm(path - start, axis=1)))
        goal, glob = path[i], np.vstack([start, path[1:i + 1]])
    else:
        goal, glob = path[-1], np.vstack([start, path[1:]])
    d = glob[1] - glob[0] if len(glob) > 1 else np.array([1.0, 0.0])
    return start, float(np.arctan2(d[1], d[0])), goal, glob


def start_pose(start: np.ndarray, heading: float, cfg: EpisodeConfig, seed: int
               ) -> tuple[float, float, float]:
    """The noisy start of episode ``seed`` (the same for every depth source)."""
    rng = np.random.default_rng([int(seed), 2718])
    sx, sy, syaw = cfg.pose_noise
    return (float(start[0]) + float(rng.normal(0, sx)),
            float(start[1]) + float(rng.normal(0, sy)), heading + float(rng.normal(0, syaw)))


def run_episode(world: SyntheticWorld, source: Any, pipeline: FusionPipeline,
                robot: RobotConfig, mppi: MppiConfig, cfg: EpisodeConfig, seed: int,
                record: Any = None, record_every: int = 1,
                on_frame: Any = None, layout: int | None = None,
                oracle_labels: bool = False,
                planner: PlannerConfig | None = None) -> EpisodeResult:
    """Drive from the noisy start to the goal; ``record(state, result, controller, world,
    goal)`` (optional) returns a top-view image, every ``record_every``-th step;
    ``on_frame(k, frame)`` (optional) sees every rendered frame (a route recording).

    The runtime gets what a robot has: labels come from the depth model's own head (the
    student's segmentation) or nowhere; ``oracle_labels`` hands it the world's labels
    instead, for rows named as oracles. ``planner`` (:mod:`distill.sim.planner`) replans the
    controller's path on the costmap every ``planner.period_s``; None or ``kind: none``:
    the controller follows the scene's path."""
    start, heading, goal, path = route(world.scene.path, world.scene.loop, cfg)
    pose = start_pose(start, heading, cfg, seed)
    state = np.array([*pose, 0.0, 0.0])
    person_clear = world.cfg.person_clearance
    min_clear = clearance(world.scene, 0.0, state[:2], robot.radius, cfg.robot_height,
                          person_clear)
    if min_clear < 0:
        raise InputError(f"episode {seed}: the robot's footprint at its start "
                         f"({pose[0]:.2f}, {pose[1]:.2f}) overlaps an obstacle of scene "
                         f"{world.scene.name}; set episode.start=[x, y] in free space")
    ctrl = Controller(robot, mppi, cfg.dt, tuple(goal), path, seed=seed)
    lid = world.lidar
    spec = LidarSpec(lid.angle_min, lid.angle_increment, lid.range_min, lid.range_max,
                     lid.T_base_lidar)
    traj, frames = [state[:3].copy()], []
    ms = {"render": 0.0, "inference": 0.0, "runtime": 0.0, "planner": 0.0, "mppi": 0.0}
    replan = None if planner is None or planner.kind == "none" else \
        max(1, int(round(planner.period_s / cfg.dt)))
    replan_now = True
    no_learned = 0
    path_m, recoveries, k = 0.0, 0, 0
    # backing up needs a reverse speed; a robot without one turns on the spot instead
    recovery_u = np.array([robot.v_min, 0.0]) if robot.v_min < 0 else \
        np.array([0.0, 0.5 * robot.w_max])
    outcome = "timeout"
    progress = [(0.0, float(np.linalg.norm(goal - state[:2])))]
    recovering_until = -1.0
    n_steps = int(math.ceil(cfg.timeout_s / cfg.dt))
    for k in range(n_steps):
        t = k * cfg.dt
        if k == 0 and np.linalg.norm(goal - state[:2]) <= cfg.goal_tolerance:
            outcome = "success"   # started at the goal
            break
        t0 = time.perf_counter()
        f = world.render(k, t, tuple(state[:3]))
        ms["render"] += time.perf_counter() - t0
        if on_frame is not None:
            on_frame(k, f)
        source.feed(f)
        res = pipeline.step(RuntimeFrame(t, tuple(state[:3]), world.camera.K,
                                         world.T_base_camera, f.rgb, f.tof.depth, f.tof.conf,
                                         f.scan, spec, f.seg if oracle_labels else None))
        if pipeline.cfg.use_learned and not res.learned_fraction > 0:
            no_learned += 1
        infer_ms = res.timings_ms.get("inference", 0.0)
        ms["inference"] += infer_ms * 1e-3
        ms["runtime"] += sum(res.timings_ms.values()) * 1e-3 - infer_ms * 1e-3
        ctrl.set_costmap(res.costmap, res.costmap_origin, pipeline.cfg.costmap.resolution)
        t0 = time.perf_counter()
        if replan is not None and (replan_now or k % replan == 0):
            p = plan(res.costmap, res.costmap_origin, pipeline.cfg.costmap.resolution,
                     state[:2], path, planner)
            if p is not None:
                ctrl.set_path(p)
            replan_now = False
        ms["planner"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        u = recovery_u if t < recovering_until else ctrl.command(state)
        ms["mppi"] += time.perf_counter() - t0
        if res.speed_limit < 1.0:   # the supervisor doubts the depth: slower, or stopped
            u = np.array([float(np.clip(u[0], res.speed_limit * robot.v_min,
                                        res.speed_limit * robot.v_max)), float(u[1])])
        if record is not None and k % max(1, int(record_every)) == 0:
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
        if np.linalg.norm(goal - state[:2]) <= cfg.goal_tolerance:
            outcome = "success"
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
            if cfg.recovery_clears_costmap:
                pipeline.clear_costmap()
            replan_now = True
            progress = [(t + cfg.dt, d_goal)]
    else:
        k = n_steps
    steps = max(k, 1)
    cause = None
    if outcome != "success":   # what it hit, or what it faces where it stopped
        cause = nearest_obstacle(world.scene, k * cfg.dt, tuple(state[:3]), robot.radius,
                                 cfg.robot_height, person_clear, float(world.cfg.rig.lidar_height),
                                 ahead=outcome != "collision")[1]
    return EpisodeResult(source.name, int(seed), outcome, k * cfg.dt, path_m,
                         int(outcome == "collision"), recoveries, float(min_clear), pose,
                         np.asarray(traj), {n: v / steps * 1e3 for n, v in ms.items()}, k,
                         frames, cause, layout, pipeline.supervisor.stats(),
                         pipeline.label_source(),
                         {"frames": k, "without_learned": no_learned,
                          **pipeline.calibrator.counts} if pipeline.cfg.use_learned else {})
