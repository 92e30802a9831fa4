"""The global plan on the costmap (distill/sim/planner.py)."""

from __future__ import annotations

import numpy as np
import pytest

from distill.config import compose
from distill.core.errors import InputError
from distill.runtime.costmap import INSCRIBED, NO_INFORMATION, inflation_costs
from distill.runtime.pipeline import FusionPipeline
from distill.sim.closed_loop import build_world, pipeline_config
from distill.sim.controller import MppiConfig
from distill.sim.episode import EpisodeConfig, run_episode
from distill.sim.planner import PlannerConfig, plan
from distill.sim.robot import RobotConfig
from distill.sim.sources import DepthSource

RES = 0.05
ORIGIN = (-3.0, -3.0)          # a 6 m window (120 x 120 cells) around the origin
PATH = np.array([[-2.0, 0.0], [10.0, 0.0]])   # the centre line, on past the window


def corridor(block: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """Nav2 costs of a 1.6 m corridor along x (walls at y = +-0.8), with an optional
    lethal box (x0, x1, y0, y1)."""
    lethal = np.zeros((120, 120), bool)
    y = ORIGIN[1] + (np.arange(120) + 0.5) * RES
    x = ORIGIN[0] + (np.arange(120) + 0.5) * RES
    lethal[np.abs(y) >= 0.8, :] = True
    if block is not None:
        x0, x1, y0, y1 = block
        lethal[np.ix_((y >= y0) & (y <= y1), (x >= x0) & (x <= x1))] = True
    return inflation_costs(lethal, RES, 0.2, 0.55, 3.0)


def cost_along(costs: np.ndarray, xy: np.ndarray) -> np.ndarray:
    col = ((xy[:, 0] - ORIGIN[0]) // RES).astype(int)
    row = ((xy[:, 1] - ORIGIN[1]) // RES).astype(int)
    inside = (row >= 0) & (row < 120) & (col >= 0) & (col < 120)
    return costs[row[inside], col[inside]]


def test_an_open_corridor_is_planned_down_its_centre_and_on_along_the_path():
    p = plan(corridor(), ORIGIN, RES, np.array([-1.0, 0.3]), PATH, PlannerConfig())
    assert p is not None
    np.testing.assert_allclose(p[0], [-1.0, 0.3])
    np.testing.assert_allclose(p[-1], PATH[-1])               # on to the path's end
    inside = p[p[:, 0] < 2.5]
    # towards the target on the centre line, within the band no wall inflates (|y| < 0.25)
    assert np.abs(inside[inside[:, 0] > 0.0, 1]).max() <= 0.2
    # the target: the path's last point 0.3 m inside the window's edge
    assert np.any(np.isclose(p[:, 0], 2.7, atol=0.03) & np.isclose(p[:, 1], 0.0, atol=0.03))


def test_the_plan_goes_round_an_obstacle_on_the_centre_line_through_the_gap():
    # a 1.6 m long block from the wall at -0.8 to y = 0.15: the gap is 0.15 .. 0.8 (+0.47 m)
    costs = corridor((0.0, 1.6, -0.8, 0.15))
    p = plan(costs, ORIGIN, RES, np.array([-1.5, 0.0]), PATH, PlannerConfig())
    assert p is not None
    win = p[(p[:, 0] > -1.4) & (p[:, 0] < 2.6)]
    assert (cost_along(costs, win) < INSCRIBED).all()          # never through the footprint
    beside = win[(win[:, 0] > 0.1) & (win[:, 0] < 1.5), 1]
    assert beside.size and np.all(np.abs(beside - 0.475) <= 0.06)   # the gap's middle
    none = PlannerConfig(kind="none")
    assert none.kind == "none"   # the episode then keeps the scene's path (test_sim.py)


def test_a_blocked_corridor_plans_to_the_nearest_reachable_approach():
    costs = corridor((1.0, 1.3, -0.8, 0.8))          # a wall across the corridor
    p = plan(costs, ORIGIN, RES, np.array([-1.0, 0.0]), PATH, PlannerConfig())
    assert p is not None
    # the planned part (before the target and the path beyond) stays in front of the wall
    k = int(np.argmax(p[:, 0] > 0.5 + 0.2))
    planned = p[:k + 1]
    assert planned[-1, 0] < 1.0 - 0.2 and (cost_along(costs, planned) < INSCRIBED).all()


def test_unknown_cells_and_an_enclosed_or_outside_robot():
    costs = corridor()
    costs[:, 70:72] = NO_INFORMATION                    # an unseen band at x = 0.5 .. 0.6
    start = np.array([-1.0, 0.0])
    through = plan(costs, ORIGIN, RES, start, PATH, PlannerConfig())
    assert (through[:-2, 0] > 0.6).sum() > 5          # planned on through it (allow_unknown)
    stop = plan(costs, ORIGIN, RES, start, PATH, PlannerConfig(allow_unknown=False))
    k = int(np.argmax(stop[:, 0] > 0.5))               # the first point past the band is
    np.testing.assert_allclose(stop[k], [2.7, 0.0], atol=0.03)   # the target: not planned
    walled = np.full_like(costs, INSCRIBED)             # nothing the robot could move into
    assert plan(walled, ORIGIN, RES, start, PATH, PlannerConfig()) is None
    assert plan(costs, ORIGIN, RES, np.array([5.0, 0.0]), PATH, PlannerConfig()) is None


@pytest.mark.parametrize("field, value", [("kind", "astar"), ("period_s", 0.0),
                                          ("spacing", -1.0), ("margin", -0.1)])
def test_bad_planner_settings_are_named(field, value):
    with pytest.raises(InputError, match=f"planner.{field}"):
        PlannerConfig(**{field: value})


@pytest.mark.parametrize("kind", ["navfn", "none"])
def test_an_episode_follows_the_plan_round_the_pillar(kind):
    """In the closed loop the controller's path bends round the pillar on the centre line
    (navfn, replanned at 1 Hz) or stays the centre line (none)."""
    cfg = compose("sim", ["scene.length=4.0", "scene.pillars=[[2.0,1,0.45,0.4]]",
                          "rig.width=128", "rig.height=96", "episode.timeout_s=12",
                          "episode.pose_noise=[0.0,0.0,0.0]"])
    world = build_world(cfg, 0)
    robot = RobotConfig()
    src = DepthSource("gt")
    paths: list[np.ndarray] = []

    def record(state, res, ctrl, world, goal):
        paths.append(ctrl.path.copy())
        return np.zeros((1, 1, 3), np.uint8)

    res = run_episode(world, src, FusionPipeline(pipeline_config("source", robot.radius),
                                                 src.backend),
                      robot, MppiConfig(), EpisodeConfig(timeout_s=12.0, pose_noise=(0, 0, 0)),
                      0, record=record, planner=PlannerConfig(kind=kind))
    assert res.outcome == "success" and "planner" in res.ms
    # the pillar stands out of the +y wall at x = 1.8 .. 2.2: how far the path runs to -y there
    y0 = float(np.asarray(world.scene.path)[0, 1])   # the centre line's y

    def beside(p: np.ndarray) -> float:
        t = np.linspace(0, 1, 50)[:, None]
        q = np.concatenate([a + t * (b - a) for a, b in zip(p[:-1], p[1:], strict=True)])
        q = q[(q[:, 0] > 1.8) & (q[:, 0] < 2.2)]
        return float(np.max(y0 - q[:, 1])) if len(q) else 0.0

    off = [beside(p) for p in paths]
    if kind == "none":
        assert max(np.abs(off)) < 1e-6
    else:
        assert max(off) > 0.2          # the plan passes the pillar on the open side
