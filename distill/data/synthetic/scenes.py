"""The named scenes of the synthetic world, generated procedurally from a config and a seed.

- ``corridor``: walls, doors, a polished floor, glass-walled rooms with furniture behind,
  clutter and a few pedestrians (the paper's Femto Bolt corridor).
- ``glass_corridor``: the worst case: glass doors and walls on both sides, polished floor.
- ``lobby``: a hall with a matte floor and many moving pedestrians (healthy ToF).
- ``rooms``: varied furnished rooms with full depth (the general indoor set).
- ``nav_corridor``: a 12 m long, 1.2 m wide corridor with walls both sides (closed loop).
- ``hazard_route``: narrow corridors with glass, low obstacles, dark objects, polished floor
  and crossing people in the path, one layout per ``layout_seed`` (``hazard_route.py``).

Each generator is registered in :data:`SCENES` with its config dataclass; the fields are
the keys of ``conf/scene/<name>.yaml``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from distill.core.classes import FURNITURE, GLASS, OTHER, WALL
from distill.core.errors import InputError
from distill.data.synthetic.hazard_route import HazardRouteConfig, hazard_route
from distill.data.synthetic.scene import Pedestrian, Scene, SceneBuilder

_CLOTHES = ("clothes_light", "clothes_dark", "clothes_colour")


def _person(rng: np.random.Generator, start, end, speed=(0.8, 1.4), pause=(0.0, 2.0)):
    return Pedestrian(start=tuple(start), end=tuple(end), speed=float(rng.uniform(*speed)),
                      phase=float(rng.uniform(0, 30)), clothes=str(rng.choice(_CLOTHES)),
                      legs=str(rng.choice(_CLOTHES)), height=float(rng.uniform(1.55, 1.9)),
                      pause=float(rng.uniform(*pause)))


def _clutter(b: SceneBuilder, rng: np.random.Generator, x: float, y: float) -> None:
    with b.group():
        _clutter_piece(b, rng, x, y)


def _clutter_piece(b: SceneBuilder, rng: np.random.Generator, x: float, y: float) -> None:
    kind = rng.integers(0, 4)
    if kind == 0:
        s = rng.uniform(0.3, 0.6)
        b.block(x, y, s, s, rng.uniform(0.3, 0.7), "clutter_cardboard", OTHER)
    elif kind == 1:
        b.cylinder(x, y, rng.uniform(0.15, 0.25), 0, rng.uniform(0.4, 0.9), "clutter_plastic",
                   OTHER)
    elif kind == 2:
        b.cylinder(x, y, 0.18, 0, 0.35, "clutter_plastic", OTHER)
        b.cylinder(x, y, rng.uniform(0.25, 0.4), 0.35, rng.uniform(0.9, 1.5), "plant", OTHER)
    else:
        b.block(x, y, 0.5, 0.4, rng.uniform(0.9, 1.2), "furniture_white", FURNITURE)


def _room_furniture(b: SceneBuilder, rng: np.random.Generator, x0, x1, y0, y1,
                    dark: float = 0.0) -> None:
    """Tables with chairs, shelves and cabinets inside a rectangle (a meeting room/office)."""
    w, d = x1 - x0, y1 - y0
    fabric = "furniture_fabric_dark" if rng.random() < dark else "furniture_fabric"
    if w > 2.0 and d > 2.0:
        cx, cy = (x0 + x1) / 2 + rng.uniform(-0.3, 0.3), (y0 + y1) / 2 + rng.uniform(-0.3, 0.3)
        sx, sy = min(w - 1.4, rng.uniform(1.2, 2.4)), min(d - 1.4, rng.uniform(0.8, 1.2))
        b.table(cx, cy, sx, sy)
        for k in range(int(rng.integers(2, 5))):
            side = 1 if k % 2 else -1
            b.chair(cx + rng.uniform(-sx / 2 + 0.3, sx / 2 - 0.3), cy + side * (sy / 2 + 0.35),
                    -side * np.pi / 2, fabric)
    if rng.random() < 0.7:
        b.block(x0 + rng.uniform(0.3, max(0.31, w - 0.3)), y1 - 0.25, rng.uniform(0.8, 1.6), 0.4,
                rng.uniform(1.0, 2.0), str(rng.choice(["furniture_wood", "furniture_white",
                                                       "furniture_metal"])))
    if rng.random() < 0.5:
        b.block(x0 + 0.3, y0 + rng.uniform(0.4, max(0.5, d - 0.4)), 0.45, 0.8, 0.75,
                "furniture_white")


@dataclass
class CorridorConfig:
    length: float = 30.0
    width: float = 2.4
    height: float = 2.7
    room_depth: float = 4.0
    glass_fraction: float = 0.7  # share of the left wall that is glass
    doors: int = 5  # doors in the right wall
    dark_door_fraction: float = 0.4
    clutter: int = 6
    pedestrians: int = 3
    floor: str = "floor_tile_polished"
    light_spacing: float = 3.0
    turn_margin: float = 5.0  # the robot turns round this far from the end walls


def corridor(cfg: CorridorConfig, rng: np.random.Generator) -> Scene:
    b = SceneBuilder("corridor", ceiling_height=cfg.height, floor=cfg.floor)
    L, hw = cfg.length, cfg.width / 2
    b.wall(0, -hw, 0, hw + cfg.room_depth)
    b.wall(L, -hw, L, hw + cfg.room_depth)
    b.wall(0, -hw, L, -hw, "wall_paint_beige")
    # left side: rooms behind glass or solid wall segments
    x, glass_len = 0.0, 0.0
    while x < L - 0.5:
        seg = float(min(L - x, rng.uniform(3.0, 6.0)))
        # glass where the running glass share is below the target: every instance of the
        # scene has about the same amount of glass, so sequences are comparable
        if glass_len + seg / 2 <= cfg.glass_fraction * (x + seg):
            glass_len += seg
            b.glass_wall(x, x + seg, hw, "glass_clear" if rng.random() < 0.7 else "glass_tinted")
        else:
            b.wall(x, hw, x + seg, hw, "wall_paint_white")
        b.wall(x + seg, hw, x + seg, hw + cfg.room_depth, "wall_paint_white")
        _room_furniture(b, rng, x + 0.1, x + seg - 0.1, hw + 0.1, hw + cfg.room_depth - 0.1)
        x += seg
    b.wall(0, hw + cfg.room_depth, L, hw + cfg.room_depth, "wall_paint_white")
    # right side: doors (slightly recessed panels) and clutter against the wall
    for xd in np.sort(rng.uniform(1.5, L - 1.5, cfg.doors)):
        mat = "door_dark" if rng.random() < cfg.dark_door_fraction else "door_wood"
        # doors are "other", as in the NYU class table: a doorway must stay passable
        b.box((xd - 0.45, -hw + 0.06, 0), (xd + 0.45, -hw + 0.09, 2.1), mat, OTHER)
    for xc in rng.uniform(1.0, L - 1.0, cfg.clutter):
        _clutter(b, rng, float(xc), -hw + 0.35)
    for k in range(cfg.pedestrians):
        y = float(rng.uniform(-hw + 0.4, hw - 0.4))
        b.pedestrians.append(_person(rng, (rng.uniform(1, L / 2), y), (rng.uniform(L / 2, L - 1),
                                                                       y + 0.1 * (k - 1))))
    for xl in np.arange(cfg.light_spacing / 2, L, cfg.light_spacing):
        b.light(float(xl), 0.0, float(rng.uniform(0.8, 1.2)))
    yoff = float(rng.uniform(-0.25, 0.25))
    m = cfg.turn_margin
    return b.build([(m, yoff), (L - m, -yoff)], loop=False,
                   bounds=(-0.5, -hw - 0.5, L + 0.5, hw + cfg.room_depth + 0.5))


@dataclass
class GlassCorridorConfig:
    length: float = 24.0
    width: float = 2.2
    height: float = 2.7
    room_depth: float = 6.0
    dark_interior_fraction: float = 0.8
    pedestrians: int = 1
    floor: str = "floor_stone_polished"
    light_spacing: float = 4.0
    turn_margin: float = 5.0


def glass_corridor(cfg: GlassCorridorConfig, rng: np.random.Generator) -> Scene:
    b = SceneBuilder("glass_corridor", ceiling_height=cfg.height, floor=cfg.floor,
                     ceiling="wall_paint_grey")
    L, hw, D = cfg.length, cfg.width / 2, cfg.room_depth
    b.wall(0, -hw - D, 0, hw + D, "door_dark")
    b.wall(L, -hw - D, L, hw + D, "glass_tinted", cls=GLASS)
    for side in (1, -1):
        y = side * hw
        x = 0.0
        while x < L - 0.5:
            seg = float(min(L - x, rng.uniform(2.5, 5.0)))
            b.glass_wall(x, x + seg, y, "glass_tinted" if rng.random() < 0.5 else "glass_clear",
                         pane=float(rng.uniform(0.9, 1.4)))
            b.wall(x + seg, y, x + seg, y + side * D, "door_dark")
            if rng.random() < 0.5:
                lo, hi = sorted((y + side * 0.1, y + side * (D - 0.1)))
                _room_furniture(b, rng, x + 0.1, x + seg - 0.1, lo, hi,
                                dark=cfg.dark_interior_fraction)
            x += seg
        b.wall(0, side * (hw + D), L, side * (hw + D), "door_dark")
    for _ in range(cfg.pedestrians):
        b.pedestrians.append(_person(rng, (rng.uniform(2, 8), rng.uniform(-0.5, 0.5)),
                                     (rng.uniform(12, L - 2), rng.uniform(-0.5, 0.5))))
    for xl in np.arange(cfg.light_spacing / 2, L, cfg.light_spacing):
        b.light(float(xl), 0.0, float(rng.uniform(0.6, 0.9)))
    yoff = float(rng.uniform(-0.2, 0.2))
    m = cfg.turn_margin
    return b.build([(m, yoff), (L - m, -yoff)], loop=False,
                   bounds=(-0.5, -hw - D - 0.5, L + 0.5, hw + D + 0.5))


@dataclass
class LobbyConfig:
    size_x: float = 10.0
    size_y: float = 8.0
    height: float = 3.0
    pedestrians: int = 10
    furniture_groups: int = 3
    floor: str = "floor_tile_matte"


def lobby(cfg: LobbyConfig, rng: np.random.Generator) -> Scene:
    b = SceneBuilder("lobby", ceiling_height=cfg.height, floor=cfg.floor)
    X, Y = cfg.size_x, cfg.size_y
    walls = ["wall_paint_white", "wall_paint_beige", "wall_paint_white", "wall_paint_beige"]
    b.wall(0, 0, X, 0, walls[0])
    b.wall(X, 0, X, Y, walls[1])
    b.wall(0, Y, X, Y, walls[2])
    b.wall(0, 0, 0, Y, walls[3])
    for _ in range(cfg.furniture_groups):
        cx, cy = rng.uniform(1.5, X - 1.5), float(rng.choice([1.0, Y - 1.0]))
        b.sofa(cx, cy, 1.8, 0.8)
        b.table(cx, cy - np.sign(cy - Y / 2) * 1.0, 1.0, 0.6, height=0.45)
    for xc in rng.uniform(0.6, X - 0.6, 3):
        _clutter(b, rng, float(xc), float(rng.choice([0.4, Y - 0.4])))
    for _ in range(cfg.pedestrians):
        b.pedestrians.append(_person(rng, (rng.uniform(0.8, X - 0.8), rng.uniform(1.8, Y - 1.8)),
                                     (rng.uniform(0.8, X - 0.8), rng.uniform(1.8, Y - 1.8)),
                                     pause=(0.0, 4.0)))
    for xl in np.linspace(1.5, X - 1.5, 3):
        for yl in np.linspace(1.5, Y - 1.5, 3):
            b.light(float(xl), float(yl), float(rng.uniform(0.9, 1.3)))
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    rx, ry = X / 2 - 2.2, Y / 2 - 2.2
    path = np.stack([X / 2 + rx * np.cos(a), Y / 2 + ry * np.sin(a)], 1)
    return b.build(path, loop=True, bounds=(-0.5, -0.5, X + 0.5, Y + 0.5))


@dataclass
class RoomsConfig:
    size_x: tuple[float, float] = (3.5, 6.5)
    size_y: tuple[float, float] = (3.0, 5.0)
    height: tuple[float, float] = (2.4, 2.9)
    pedestrians: tuple[int, int] = (0, 2)
    furniture: tuple[int, int] = (4, 8)
    glass_probability: float = 0.15  # a glass cabinet or window pane now and then


_FLOORS = ("floor_tile_matte", "floor_wood", "floor_carpet")
_WALLS = ("wall_paint_white", "wall_paint_beige", "wall_paint_grey")


def rooms(cfg: RoomsConfig, rng: np.random.Generator) -> Scene:
    X, Y = rng.uniform(*cfg.size_x), rng.uniform(*cfg.size_y)
    b = SceneBuilder("rooms", ceiling_height=float(rng.uniform(*cfg.height)),
                     floor=str(rng.choice(_FLOORS)))
    wall = str(rng.choice(_WALLS))
    b.wall(0, 0, X, 0, wall)
    b.wall(X, 0, X, Y, wall)
    b.wall(0, Y, X, Y, wall)
    b.wall(0, 0, 0, Y, wall)
    if rng.random() < 0.6:
        xd = float(rng.uniform(0.5, X - 1.5))
        b.box((xd, Y - 0.1, 0), (xd + 0.9, Y - 0.07, 2.05), "door_wood", OTHER)
    n = int(rng.integers(cfg.furniture[0], cfg.furniture[1] + 1))
    for _ in range(n):
        kind = rng.integers(0, 6)
        along_x = rng.random() < 0.5
        cx = float(rng.uniform(0.5, X - 0.5)) if along_x else float(rng.choice([0.35, X - 0.35]))
        cy = float(rng.choice([0.35, Y - 0.35])) if along_x else float(rng.uniform(0.5, Y - 0.5))
        if kind == 0:
            b.block(cx, cy, 0.9 if along_x else 0.4, 0.4 if along_x else 0.9,
                    rng.uniform(1.2, 2.0), str(rng.choice(["furniture_wood", "furniture_white"])))
        elif kind == 1:
            b.sofa(cx, cy, 1.8 if along_x else 0.85, 0.85 if along_x else 1.8,
                   str(rng.choice(["furniture_fabric", "furniture_fabric_dark"])))
        elif kind == 2:
            b.block(cx, cy, 1.4 if along_x else 2.0, 2.0 if along_x else 1.4, 0.55,
                    "furniture_fabric")
        elif kind == 3:
            _clutter(b, rng, cx, cy)
        elif kind == 4:
            b.block(cx, cy, 0.5, 0.5, 0.75, "furniture_white")
        else:
            tx, ty = rng.uniform(1.5, X - 1.5), rng.uniform(1.5, Y - 1.5)
            b.table(float(tx), float(ty), 1.2, 0.8)
            b.chair(float(tx) - 0.9, float(ty), 0.0)
            b.chair(float(tx) + 0.9, float(ty), np.pi)
    if rng.random() < cfg.glass_probability:
        x0 = float(rng.uniform(0.5, X - 1.8))
        b.box((x0, 0.06, 0.9), (x0 + 1.2, 0.08, 2.0), "glass_clear", GLASS)
    for _ in range(int(rng.integers(cfg.pedestrians[0], cfg.pedestrians[1] + 1))):
        b.pedestrians.append(_person(rng, (rng.uniform(1, X - 1), rng.uniform(1, Y - 1)),
                                     (rng.uniform(1, X - 1), rng.uniform(1, Y - 1)),
                                     speed=(0.4, 1.0), pause=(1.0, 5.0)))
    b.light(X / 2, Y / 2, float(rng.uniform(0.7, 1.4)))
    if rng.random() < 0.5:
        b.light(float(rng.uniform(0.5, X - 0.5)), float(rng.uniform(0.5, Y - 0.5)), 0.6)
    a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    rx, ry = max(0.3, X / 2 - 1.3), max(0.3, Y / 2 - 1.3)
    path = np.stack([X / 2 + rx * np.cos(a), Y / 2 + ry * np.sin(a)], 1)
    return b.build(path, loop=True, bounds=(-0.5, -0.5, X + 0.5, Y + 0.5))


@dataclass
class NavCorridorConfig:
    length: float = 12.0  # metres of corridor the robot drives
    width: float = 1.2  # passable width between the walls
    height: float = 2.5
    end_margin: float = 0.6
    floor: str = "floor_tile_matte"
    # pillars standing out of the walls: [x, side (+1 left / -1 right), depth into the
    # corridor, length along it] in metres; none in the paper's corridor
    pillars: tuple = ()


def nav_corridor(cfg: NavCorridorConfig, rng: np.random.Generator) -> Scene:
    b = SceneBuilder("nav_corridor", ceiling_height=cfg.height, floor=cfg.floor)
    L, hw, m = cfg.length, cfg.width / 2, cfg.end_margin
    t = 0.12
    b.wall(-m, -hw - t / 2, L + m, -hw - t / 2, "wall_paint_beige", t)
    b.wall(-m, hw + t / 2, L + m, hw + t / 2, "wall_paint_white", t)
    b.wall(-m - t / 2, -hw - t, -m - t / 2, hw + t, "wall_paint_grey", t)
    b.wall(L + m + t / 2, -hw - t, L + m + t / 2, hw + t, "wall_paint_grey", t)
    for i, p in enumerate(cfg.pillars):
        if len(p) != 4 or p[1] not in (1, -1) or not 0 < p[2] < cfg.width or p[3] <= 0:
            raise InputError(f"scene.pillars[{i}]: [x, side +1|-1, depth (0, width), length "
                             f"> 0] expected, got {list(p)}")
        x, side, depth, length = (float(v) for v in p)
        inner = side * (hw - depth)
        b.box((x - length / 2, min(inner, side * hw), 0.0),
              (x + length / 2, max(inner, side * hw), cfg.height), "wall_paint_grey", WALL)
    for xl in np.arange(1.0, L, 2.0):
        b.light(float(xl), 0.0, float(rng.uniform(0.8, 1.1)))
    return b.build([(0.0, 0.0), (L, 0.0)], loop=False,
                   bounds=(-m - 0.5, -hw - 0.5, L + m + 0.5, hw + 0.5))


SCENES: dict[str, tuple[type, Callable[..., Scene]]] = {
    "corridor": (CorridorConfig, corridor),
    "glass_corridor": (GlassCorridorConfig, glass_corridor),
    "lobby": (LobbyConfig, lobby),
    "rooms": (RoomsConfig, rooms),
    "nav_corridor": (NavCorridorConfig, nav_corridor),
    "hazard_route": (HazardRouteConfig, hazard_route),
}
