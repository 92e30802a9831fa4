"""MPPI over the local costmap (``pytorch-mppi``), with goal, path and obstacle costs.

Each control step samples ``samples`` control sequences around the previous plan, rolls them
out ``horizon`` steps through the robot model (:func:`distill.sim.robot.step`) and weights
them by their cost:

* obstacle: the costmap's Nav2 cost under the footprint centre. A cell at or above
  ``INSCRIBED`` (the footprint would touch a lethal cell) costs ``collision_cost``; an
  inflated cell ``w_obstacle * cost / 252``; an unknown cell (255, with
  ``track_unknown``) ``unknown_cost``. Cells outside the window cost nothing (the costmap
  knows nothing there);
* path: ``w_path`` per metre away from the global path (a polyline: the corridor's centre,
  or the planner's path on the costmap, :mod:`distill.sim.planner`);
* goal: ``w_goal`` per metre from the goal at every step, ``w_terminal`` at the last;
* reversing: ``w_reverse`` per m/s of backward speed (reverse is for recovery).

The sampled rollouts of the last command are kept (:attr:`Controller.rollouts`) for the
episode animation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from distill.core.errors import InputError
from distill.runtime.costmap import INSCRIBED, MAX_NON_OBSTACLE, NO_INFORMATION
from distill.sim.robot import RobotConfig, step


@dataclass
class MppiConfig:
    samples: int = 256
    horizon: int = 20            # steps of dt
    temperature: float = 0.5     # MPPI lambda
    noise_v: float = 0.3         # sampling std of the linear velocity command (m/s)
    noise_w: float = 0.8         # ... of the angular velocity command (rad/s)
    w_obstacle: float = 4.0
    collision_cost: float = 1000.0
    unknown_cost: float = 0.0    # per step in a cell the costmap has not seen (255)
    w_path: float = 1.0
    w_goal: float = 2.0
    w_terminal: float = 20.0
    w_reverse: float = 2.0

    def __post_init__(self) -> None:
        for k in ("samples", "horizon"):
            if int(getattr(self, k)) < 1:
                raise InputError(f"mppi.{k} must be >= 1, got {getattr(self, k)}")
        for k in ("temperature", "noise_v", "noise_w"):
            if not getattr(self, k) > 0:
                raise InputError(f"mppi.{k} must be > 0, got {getattr(self, k)}")


class Controller:
    """MPPI steering the robot to ``goal`` along ``path`` over the latest costmap."""

    def __init__(self, robot: RobotConfig, cfg: MppiConfig, dt: float,
                 goal: tuple[float, float], path: np.ndarray, seed: int = 0):
        from pytorch_mppi import MPPI

        self.robot, self.cfg, self.dt = robot, cfg, float(dt)
        self.goal = torch.tensor(goal, dtype=torch.float32)
        self.set_path(path)
        self.grid = torch.zeros((1, 1))
        self.origin = (0.0, 0.0)
        self.resolution = 1.0
        self.rollouts: np.ndarray | None = None
        torch.manual_seed(seed)   # pytorch-mppi samples its noise from torch's global RNG
        self.mppi = MPPI(self._dynamics, self._running_cost, nx=5,
                         noise_sigma=torch.diag(torch.tensor([cfg.noise_v ** 2,
                                                              cfg.noise_w ** 2])),
                         num_samples=int(cfg.samples), horizon=int(cfg.horizon),
                         lambda_=float(cfg.temperature),
                         u_min=torch.tensor([robot.v_min, -robot.w_max]),
                         u_max=torch.tensor([robot.v_max, robot.w_max]),
                         terminal_state_cost=self._terminal_cost)

    # -- the model and the costs ---------------------------------------------------------------

    def _dynamics(self, state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return step(state, u, self.dt, self.robot)

    def obstacle_cost(self, xy: torch.Tensor) -> torch.Tensor:
        """Cost of footprint centres ``xy`` (..., 2) on the current costmap."""
        h, w = self.grid.shape
        col = torch.floor((xy[..., 0] - self.origin[0]) / self.resolution).long()
        row = torch.floor((xy[..., 1] - self.origin[1]) / self.resolution).long()
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        c = self.grid[row.clamp(0, h - 1), col.clamp(0, w - 1)] * inside
        cost = torch.where(c >= INSCRIBED, torch.full_like(c, self.cfg.collision_cost),
                           self.cfg.w_obstacle * c / MAX_NON_OBSTACLE)
        return torch.where(c == NO_INFORMATION, torch.full_like(c, self.cfg.unknown_cost), cost)

    def path_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """Distance (m) of points ``xy`` (..., 2) to the path polyline."""
        rel = xy[..., None, :] - self.seg_a                     # (..., S, 2)
        t = ((rel * self.seg_d).sum(-1) / self.seg_len2).clamp(0.0, 1.0)
        d = rel - t[..., None] * self.seg_d
        return d.norm(dim=-1).min(-1).values

    def _running_cost(self, state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        cfg, xy = self.cfg, state[:, :2]
        return (self.obstacle_cost(xy) + cfg.w_path * self.path_distance(xy)
                + cfg.w_goal * (xy - self.goal).norm(dim=-1)
                + cfg.w_reverse * (-state[:, 3]).clamp_min(0.0))

    def _terminal_cost(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        self.rollouts = states[0, :, :, :2].numpy().copy()      # (K, T, 2) for the animation
        return self.cfg.w_terminal * (states[..., -1, :2] - self.goal).norm(dim=-1)

    # -- use -----------------------------------------------------------------------------------

    def set_costmap(self, costs: np.ndarray, origin_xy: tuple[float, float],
                    resolution: float) -> None:
        """The costmap (Nav2 costs, rows +y) to plan on until the next call."""
        self.grid = torch.from_numpy(np.asarray(costs, np.float32))
        self.origin = (float(origin_xy[0]), float(origin_xy[1]))
        self.resolution = float(resolution)

    def set_path(self, path: np.ndarray) -> None:
        """The path (N, 2) to follow from now on (the scene's, or a plan on the costmap)."""
        p = torch.as_tensor(np.asarray(path, np.float32).reshape(-1, 2))
        if len(p) < 2:
            raise InputError("the path needs at least two points")
        self.path = p.numpy().copy()
        self.seg_a, self.seg_d = p[:-1], p[1:] - p[:-1]
        self.seg_len2 = (self.seg_d ** 2).sum(1).clamp_min(1e-12)

    def command(self, state: np.ndarray) -> np.ndarray:
        """The velocity command (v, w) for robot state (x, y, yaw, v, w)."""
        u = self.mppi.command(torch.as_tensor(np.asarray(state, np.float32)))
        return u.numpy().astype(np.float64)

    def plan(self, state: np.ndarray) -> np.ndarray:
        """The nominal plan's (T, 2) positions from ``state`` (for the animation)."""
        s = self.mppi.get_rollouts(torch.as_tensor(np.asarray(state, np.float32)))
        return s[0, :, :2].numpy()

    def reset(self) -> None:
        """Forget the plan (after a recovery manoeuvre)."""
        self.mppi.reset()
        self.rollouts = None
