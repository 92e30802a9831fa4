"""``hazard_route``: narrow corridors holding what a 2D LiDAR and a ToF camera miss.

A family of closed-loop corridors whose layout comes from ``layout_seed`` alone, apart from
the episode (world) seed, so one layout can be driven on many episode seeds and layouts can
be held out. Along the corridor, hazard stations stand out of alternating or repeated walls
into the robot's path (on the centre line the footprint hits them; a gap of ``gap`` metres
stays beside each), drawn from these kinds:

- ``glass_pane``: a frameless clear pane standing square to the wall (the LiDAR passes
  through it, the ToF gets no return);
- ``glass_door``: a clear glass door ajar, hinged at the wall and swung into the corridor
  (an oblique pane, built from short axis-aligned slabs);
- ``low_box``: a dark box lower than the LiDAR's scan plane (under 0.20 m);
- ``bench``: a board between 0.20 and 0.50 m on thin legs (the scan plane passes under it);
- ``dark_block``: a dark, low-albedo cabinet (the ToF loses it; the LiDAR sees it near).

Every layout has at least one glass station and one below or across the scan plane
(``low_box`` or ``bench``). Stretches of polished stone floor (where the ToF loses most
floor pixels) cover about ``polished_fraction`` of the length, and ``pedestrians`` people
cross the corridor between stations, from a doorway on one side to a doorway on the other
(they pause out of the corridor, in alcoves). Their timing (speed, phase, pauses) comes
from the episode seed; where they cross comes from the layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.core.classes import FLOOR, FURNITURE, GLASS, OTHER
from distill.core.errors import InputError
from distill.data.synthetic.scene import Pedestrian, Scene, SceneBuilder

KINDS = ("glass_pane", "glass_door", "low_box", "bench", "dark_block")
_GLASS = ("glass_pane", "glass_door")
_LOW = ("low_box", "bench")
_DARK = ("furniture_fabric_dark", "door_dark")
_CLOTHES = ("clothes_light", "clothes_dark", "clothes_colour")
_DOOR, _ALCOVE = 1.0, 1.2   # a doorway's width and the alcove's depth behind it (m)


@dataclass
class HazardRouteConfig:
    layout_seed: int | None = 0      # the layout; null: drawn from the world's seed and
                                     # sequence (a frame store of many layouts)
    length: float = 14.0             # metres of corridor the robot drives
    width: float | tuple[float, float] = (1.55, 1.7)  # between the walls: metres, or a
                                     # [lo, hi] range drawn per layout (off the costmap's
                                     # 5 cm lattice, as real walls are)
    height: float = 2.5
    end_margin: float = 0.6
    floor: str = "floor_tile_matte"
    polished_floor: str = "floor_stone_polished"
    polished_fraction: float = 0.5   # share of the length with the polished floor
    stations: int = 4                # hazard stations along the corridor
    kinds: tuple[str, ...] = KINDS   # what a station may be
    first_x: float = 2.5             # the first station's distance from the start
    spacing: tuple[float, float] = (2.4, 3.2)   # metres between stations
    gap: tuple[float, float] = (0.85, 0.95)     # passable width beside a station
    low_height: tuple[float, float] = (0.08, 0.16)   # top of a low box
    board_height: tuple[float, float] = (0.26, 0.45)  # top of a bench's board
    pedestrians: int = 1

    def __post_init__(self) -> None:
        bad = sorted(set(self.kinds) - set(KINDS))
        if bad or not self.kinds:
            raise InputError(f"scene.kinds: unknown hazard kinds {bad}; known: {list(KINDS)}")
        if not 0.0 <= self.polished_fraction <= 1.0:
            raise InputError(f"scene.polished_fraction must be in [0, 1], got "
                             f"{self.polished_fraction}")
        if int(self.stations) < 1:
            raise InputError(f"scene.stations must be >= 1, got {self.stations}")
        w = self.width_range
        if not 0.5 < w[0] <= w[1]:
            raise InputError(f"scene.width must be metres or [lo, hi] with 0.5 < lo <= hi, "
                             f"got {self.width}")
        lo, hi = self.gap
        if not 0.4 < lo <= hi < w[0]:
            raise InputError(f"scene.gap must be [lo, hi] with 0.4 < lo <= hi < width "
                             f"({w[0]}), got {list(self.gap)}")
        end = self.first_x + (int(self.stations) - 1) * self.spacing[1]
        if end > self.length - 1.0:
            raise InputError(f"scene: {self.stations} stations {list(self.spacing)} m apart "
                             f"from x = {self.first_x} do not fit a {self.length} m corridor "
                             f"(the last would stand at up to {end:.1f} m)")

    @property
    def width_range(self) -> tuple[float, float]:
        w = self.width
        if isinstance(w, (int, float)):
            return float(w), float(w)
        if len(w) != 2:
            raise InputError(f"scene.width must be metres or [lo, hi], got {w}")
        return float(w[0]), float(w[1])

    def layout_width(self, rng: np.random.Generator) -> float:
        """The layout's width, drawn from ``width``'s range: by a stream of the layout seed's
        own, so the rest of the layout does not depend on it, or from ``rng`` (the world's)
        where the layout seed is null."""
        lo, hi = self.width_range
        if lo == hi:
            return lo
        if self.layout_seed is not None:
            rng = np.random.default_rng([int(self.layout_seed), 4099, 1])
        return float(rng.uniform(lo, hi))


def station_kinds(cfg: HazardRouteConfig, rng: np.random.Generator) -> list[str]:
    """The kinds of the stations, in order: one glass and one low station at least (where
    ``kinds`` has them and there are enough stations), the rest drawn from ``kinds``."""
    n = int(cfg.stations)
    need = [k for k in (_pick(rng, cfg.kinds, _GLASS), _pick(rng, cfg.kinds, _LOW)) if k]
    rest = [str(rng.choice(list(cfg.kinds))) for _ in range(max(0, n - len(need)))]
    out = (need + rest)[:n]
    rng.shuffle(out)
    return out


def _pick(rng: np.random.Generator, kinds: tuple[str, ...], group: tuple[str, ...]
          ) -> str | None:
    have = [k for k in kinds if k in group]
    return str(rng.choice(have)) if have else None


def _station(b: SceneBuilder, kind: str, x: float, side: int, depth: float, hw: float,
             rng: np.random.Generator, cfg: HazardRouteConfig) -> None:
    """One hazard at ``x`` standing ``depth`` metres out of the wall on ``side`` (+1 left)."""
    wall = side * hw
    inner = side * (hw - depth)
    lo_y, hi_y = min(wall, inner), max(wall, inner)
    if kind == "glass_pane":
        b.box((x - 0.01, lo_y, 0.0), (x + 0.01, hi_y, 2.0), "glass_clear", GLASS)
    elif kind == "glass_door":
        # hinged at the wall and swung open 60 degrees, away from the oncoming robot
        leaf = depth / np.sin(np.radians(60.0))
        n = 10
        xs = x + np.linspace(0.0, leaf * np.cos(np.radians(60.0)), n + 1)
        ys = wall - side * np.linspace(0.0, depth, n + 1)
        for i in range(n):
            b.box((min(xs[i], xs[i + 1]) - 0.01, min(ys[i], ys[i + 1]), 0.0),
                  (max(xs[i], xs[i + 1]) + 0.01, max(ys[i], ys[i + 1]), 2.05),
                  "glass_clear", GLASS)
    elif kind == "low_box":
        top = float(rng.uniform(*cfg.low_height))
        length = float(rng.uniform(0.35, 0.6))
        b.box((x - length / 2, lo_y, 0.0), (x + length / 2, hi_y, top), str(rng.choice(_DARK)),
              OTHER)
    elif kind == "bench":
        top = float(rng.uniform(*cfg.board_height))
        length = float(rng.uniform(0.4, 0.7))
        material = str(rng.choice(["furniture_wood", *_DARK]))
        with b.group():
            b.box((x - length / 2, lo_y, top - 0.04), (x + length / 2, hi_y, top), material,
                  FURNITURE)
            for dx in (-1, 1):
                for y in (lo_y + 0.04, hi_y - 0.04):
                    b.cylinder(x + dx * (length / 2 - 0.04), y, 0.015, 0.0, top - 0.04,
                               "furniture_metal", FURNITURE)
    elif kind == "dark_block":
        length = float(rng.uniform(0.4, 0.7))
        b.box((x - length / 2, lo_y, 0.0), (x + length / 2, hi_y, float(rng.uniform(0.8, 1.3))),
              "furniture_fabric_dark", FURNITURE)
    else:
        raise InputError(f"scene.kinds: unknown hazard kind {kind!r}; known: {list(KINDS)}")


def _polished_stretches(b: SceneBuilder, cfg: HazardRouteConfig, rng: np.random.Generator,
                        x0: float, x1: float, hw: float) -> list[tuple[float, float]]:
    """Polished floor on about ``polished_fraction`` of [x0, x1]: thin floor slabs (class
    floor, under the obstacle band) over the matte floor, in two to three stretches."""
    total = cfg.polished_fraction * (x1 - x0)
    if total <= 0:
        return []
    k = int(rng.integers(2, 4))
    lengths = rng.dirichlet(np.ones(k)) * total
    free = (x1 - x0) - total
    gaps = rng.dirichlet(np.ones(k + 1)) * free
    out, x = [], x0
    for g, s in zip(gaps[:-1], lengths, strict=True):
        x += float(g)
        b.box((x, -hw, -0.02), (x + float(s), hw, 0.002), cfg.polished_floor, FLOOR)
        out.append((x, x + float(s)))
        x += float(s)
    return out


def hazard_route(cfg: HazardRouteConfig, rng: np.random.Generator) -> Scene:
    """One layout (from ``cfg.layout_seed``, else from ``rng``); the people's timing from
    ``rng``."""
    lay = rng if cfg.layout_seed is None else np.random.default_rng([int(cfg.layout_seed),
                                                                      4099])
    b = SceneBuilder("hazard_route", ceiling_height=cfg.height, floor=cfg.floor)
    width = cfg.layout_width(lay)
    L, hw, m = cfg.length, width / 2, cfg.end_margin
    t = 0.12
    walls = ("wall_paint_white", "wall_paint_beige", "wall_paint_grey")
    kinds = station_kinds(cfg, lay)
    xs = [float(cfg.first_x)]
    for _ in kinds[1:]:
        xs.append(xs[-1] + float(lay.uniform(*cfg.spacing)))
    # doorways for the people, half-way between stations (or past the last one)
    doors = [(xs[i] + xs[i + 1]) / 2 if i + 1 < len(xs) else xs[i] + 1.2
             for i in range(int(cfg.pedestrians))]
    for side in (-1, 1):
        mat, y = str(lay.choice(walls)), side * (hw + t / 2)
        x0 = -m
        for xd in sorted(doors):
            b.wall(x0, y, xd - _DOOR / 2, y, mat, t)
            # an alcove behind the doorway, where a person waits out of the corridor
            for xa in (xd - _DOOR / 2, xd + _DOOR / 2):
                b.wall(xa, side * hw, xa, side * (hw + _ALCOVE), mat, t)
            b.wall(xd - _DOOR / 2, side * (hw + _ALCOVE), xd + _DOOR / 2, side * (hw + _ALCOVE),
                   mat, t)
            x0 = xd + _DOOR / 2
        b.wall(x0, y, L + m, y, mat, t)
    b.wall(-m - t / 2, -hw - t, -m - t / 2, hw + t, "wall_paint_grey", t)
    b.wall(L + m + t / 2, -hw - t, L + m + t / 2, hw + t, "wall_paint_grey", t)
    _polished_stretches(b, cfg, lay, 0.5, L, hw)
    side = int(lay.choice([-1, 1]))
    for kind, x in zip(kinds, xs, strict=True):
        gap = float(lay.uniform(*cfg.gap))
        _station(b, kind, x + float(lay.uniform(-0.2, 0.2)), side, width - gap, hw, lay,
                 cfg)
        side = side if lay.random() < 0.25 else -side
    for xd in doors:
        b.pedestrians.append(Pedestrian(
            start=(xd, -hw - _ALCOVE / 2), end=(xd, hw + _ALCOVE / 2),
            speed=float(rng.uniform(0.6, 1.0)), phase=float(rng.uniform(0, 30)),
            clothes=str(lay.choice(_CLOTHES)), legs=str(lay.choice(_CLOTHES)),
            height=float(lay.uniform(1.55, 1.9)), pause=float(rng.uniform(2.0, 6.0))))
    for xl in np.arange(1.0, L, 2.0):
        b.light(float(xl), 0.0, float(lay.uniform(0.8, 1.1)))
    # the hazards stand in the path on purpose: nothing is cleared from it
    return b.build([(0.0, 0.0), (L, 0.0)], loop=False,
                   bounds=(-m - 0.5, -hw - _ALCOVE - 0.5, L + m + 0.5, hw + _ALCOVE + 0.5),
                   clearance=None)
