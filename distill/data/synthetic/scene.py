"""Scene description: static primitives, pedestrians that move with time, lights, a path.

A :class:`SceneBuilder` offers furniture-level helpers (tables with legs, chairs, shelves,
glass walls with frames, people) on top of boxes and vertical cylinders, so scene
generators in ``scenes.py`` read like floor plans. ``Scene.primitives(t)`` gives the
:class:`~distill.data.synthetic.raycast.Primitives` at time ``t`` in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from distill.core.classes import FLOOR, FURNITURE, GLASS, OTHER, PERSON, WALL
from distill.core.errors import InputError
from distill.data.synthetic.materials import TABLE
from distill.data.synthetic.raycast import Primitives
from distill.data.synthetic.surface import Light

PERSON_LEG_TOP, PERSON_TORSO_TOP, PERSON_HEIGHT = 0.85, 1.45, 1.75


@dataclass
class Pedestrian:
    """A person walking back and forth between two points at constant speed."""

    start: tuple[float, float]
    end: tuple[float, float]
    speed: float  # m/s
    phase: float  # seconds offset along the walk
    clothes: str
    legs: str
    height: float = PERSON_HEIGHT
    pause: float = 0.0  # seconds standing at each end

    def position(self, t: float) -> tuple[float, float, float, float]:
        """(x, y, heading, gait phase in radians) at time t."""
        p0, p1 = np.array(self.start), np.array(self.end)
        length = float(np.linalg.norm(p1 - p0))
        if length < 1e-6 or self.speed <= 0:
            return float(p0[0]), float(p0[1]), 0.0, 0.0
        walk = length / self.speed
        period = 2 * (walk + self.pause)
        s = (t + self.phase) % period
        if s < walk:
            f, forward, moving = s / walk, True, True
        elif s < walk + self.pause:
            f, forward, moving = 1.0, False, False
        elif s < 2 * walk + self.pause:
            f, forward, moving = 1.0 - (s - walk - self.pause) / walk, False, True
        else:
            f, forward, moving = 0.0, True, False
        p = p0 + f * (p1 - p0)
        d = (p1 - p0) if forward else (p0 - p1)
        heading = float(np.arctan2(d[1], d[0]))
        gait = (t + self.phase) * self.speed / 0.7 * np.pi if moving else 0.0
        return float(p[0]), float(p[1]), heading, float(gait)

    def cylinders(self, t: float, avoid: tuple[float, float] | None = None,
                  clearance: float = 0.0) -> list[tuple[tuple[float, ...], str]]:
        """Legs, torso and head as (cx, cy, r, z0, z1) cylinders with their materials.

        A person closer than ``clearance`` to ``avoid`` (the robot) steps aside to that
        distance, so nobody walks through the robot and its camera.
        """
        x, y, h, gait = self.position(t)
        if avoid is not None:
            dx, dy = x - avoid[0], y - avoid[1]
            d = float(np.hypot(dx, dy))
            if d < clearance:
                ux, uy = (dx / d, dy / d) if d > 1e-6 else (-np.sin(h), np.cos(h))
                x, y = avoid[0] + ux * clearance, avoid[1] + uy * clearance
        fwd = np.array([np.cos(h), np.sin(h)])
        left = np.array([-fwd[1], fwd[0]])
        s = self.height / PERSON_HEIGHT
        out = []
        for side in (-1, 1):
            swing = 0.18 * np.sin(gait) * side
            lx, ly = np.array([x, y]) + 0.1 * side * left + swing * fwd
            out.append(((lx, ly, 0.07, 0.0, PERSON_LEG_TOP * s), self.legs))
        out.append(((x, y, 0.2, PERSON_LEG_TOP * s, PERSON_TORSO_TOP * s), self.clothes))
        out.append(((x, y, 0.085, PERSON_TORSO_TOP * s, PERSON_TORSO_TOP * s + 0.07),
                    "skin"))
        out.append(((x, y, 0.11, PERSON_TORSO_TOP * s + 0.07, self.height), "skin"))
        return out


@dataclass
class Scene:
    name: str
    box_min: np.ndarray
    box_max: np.ndarray
    box_material: np.ndarray
    box_class: np.ndarray
    cyl: np.ndarray
    cyl_material: np.ndarray
    cyl_class: np.ndarray
    floor_material: int
    ceiling_height: float
    ceiling_material: int
    lights: list[Light]
    pedestrians: list[Pedestrian]
    path: np.ndarray  # (K, 2) waypoints of the robot in the map frame
    loop: bool  # closed path (drive around) or open (drive there and back)
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax of the map

    def primitives(self, t: float, robot: tuple[float, float] | None = None,
                   clearance: float = 0.0) -> Primitives:
        """Everything at time ``t``; pedestrians keep ``clearance`` from ``robot`` (x, y)."""
        cyl, mat = [self.cyl], [self.cyl_material]
        cls = [self.cyl_class]
        for p in self.pedestrians:
            for c, m in p.cylinders(t, robot, clearance):
                cyl.append(np.array([c], np.float32))
                mat.append(np.array([TABLE.id(m)], np.int16))
                cls.append(np.array([PERSON], np.uint8))
        return Primitives(
            self.box_min, self.box_max, self.box_material, self.box_class,
            np.concatenate(cyl).astype(np.float32).reshape(-1, 5),
            np.concatenate(mat).astype(np.int16), np.concatenate(cls).astype(np.uint8),
            self.floor_material, FLOOR, self.ceiling_height, self.ceiling_material, OTHER)

    def moving_objects(self, t: float, robot: tuple[float, float] | None = None,
                       clearance: float = 0.0) -> list[tuple[int, int, tuple[float, ...]]]:
        """(pedestrian id, class, (cx, cy, r, z0, z1)) of every moving cylinder at time t."""
        return [(i, PERSON, c) for i, p in enumerate(self.pedestrians)
                for c, _ in p.cylinders(t, robot, clearance)]


@dataclass
class SceneBuilder:
    """Accumulates primitives; helpers take metres and material names."""

    name: str
    ceiling_height: float = 2.7
    floor: str = "floor_tile_matte"
    ceiling: str = "ceiling"
    boxes: list[tuple[tuple[float, ...], tuple[float, ...], str, int]] = field(
        default_factory=list)
    cyls: list[tuple[tuple[float, ...], str, int]] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    pedestrians: list[Pedestrian] = field(default_factory=list)
    groups: dict[str, list[int]] = field(default_factory=lambda: {"box": [], "cyl": []})
    _group: int = 0
    _in_group: bool = False

    def _next_group(self, kind: str) -> None:
        if not self._in_group:
            self._group += 1
        self.groups[kind].append(self._group)

    def group(self):
        """Context manager: primitives added inside form one piece (removed together)."""
        builder = self

        class _Group:
            def __enter__(self):
                builder._group += 1
                builder._in_group = True

            def __exit__(self, *exc):
                builder._in_group = False

        return _Group()

    def box(self, lo, hi, material: str, cls: int) -> None:
        lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
        self.boxes.append((tuple(lo), tuple(hi), material, cls))
        self._next_group("box")

    def cylinder(self, cx, cy, r, z0, z1, material: str, cls: int) -> None:
        self.cyls.append(((cx, cy, r, z0, z1), material, cls))
        self._next_group("cyl")

    def wall(self, x0, y0, x1, y1, material="wall_paint_white", thickness=0.12,
             z0=0.0, z1=None, cls=WALL) -> None:
        """An axis-aligned wall from (x0, y0) to (x1, y1) (one of them must be constant)."""
        z1 = self.ceiling_height if z1 is None else z1
        h = thickness / 2
        if abs(y1 - y0) < 1e-9:
            self.box((min(x0, x1), y0 - h, z0), (max(x0, x1), y0 + h, z1), material, cls)
        elif abs(x1 - x0) < 1e-9:
            self.box((x0 - h, min(y0, y1), z0), (x0 + h, max(y0, y1), z1), material, cls)
        else:
            raise InputError("walls must be axis-aligned")

    def glass_wall(self, x0, x1, y, material="glass_clear", pane=1.2, frame=0.06,
                   sill=0.0) -> None:
        """Glass panes along x at constant y, with metal frame posts between panes."""
        n = max(1, int(round((x1 - x0) / pane)))
        xs = np.linspace(x0, x1, n + 1)
        for a, b in zip(xs[:-1], xs[1:], strict=True):
            self.box((a + frame / 2, y - 0.01, sill), (b - frame / 2, y + 0.01,
                     self.ceiling_height), material, GLASS)
        for x in xs:
            self.box((x - frame / 2, y - 0.04, 0), (x + frame / 2, y + 0.04,
                     self.ceiling_height), "metal_frame", WALL)
        if sill > 0:
            self.box((x0, y - 0.06, 0), (x1, y + 0.06, sill), "wall_paint_grey", WALL)

    def table(self, cx, cy, sx, sy, height=0.74, material="furniture_wood",
              leg="furniture_metal") -> None:
        with self.group():
            self.box((cx - sx / 2, cy - sy / 2, height - 0.04), (cx + sx / 2, cy + sy / 2, height),
                     material, FURNITURE)
            for dx in (-1, 1):
                for dy in (-1, 1):
                    self.cylinder(cx + dx * (sx / 2 - 0.05), cy + dy * (sy / 2 - 0.05), 0.025, 0,
                                  height - 0.04, leg, FURNITURE)

    def chair(self, cx, cy, facing: float, material="furniture_fabric") -> None:
        with self.group():
            s = 0.22
            self.box((cx - s, cy - s, 0.42), (cx + s, cy + s, 0.47), material, FURNITURE)
            bx, by = cx - np.cos(facing) * s, cy - np.sin(facing) * s
            if abs(np.cos(facing)) > 0.7:
                self.box((bx - 0.03, cy - s, 0.47), (bx + 0.03, cy + s, 0.9), material, FURNITURE)
            else:
                self.box((cx - s, by - 0.03, 0.47), (cx + s, by + 0.03, 0.9), material, FURNITURE)
            for dx in (-1, 1):
                for dy in (-1, 1):
                    self.cylinder(cx + dx * (s - 0.03), cy + dy * (s - 0.03), 0.018, 0, 0.42,
                                  "furniture_metal", FURNITURE)

    def block(self, cx, cy, sx, sy, height, material, cls=FURNITURE, z0=0.0) -> None:
        """A solid piece (cabinet, shelf, sofa, bed, box) standing on the floor."""
        self.box((cx - sx / 2, cy - sy / 2, z0), (cx + sx / 2, cy + sy / 2, z0 + height),
                 material, cls)

    def sofa(self, cx, cy, sx, sy, material="furniture_fabric") -> None:
        with self.group():
            self.block(cx, cy, sx, sy, 0.45, material)
            if sx >= sy:
                self.box((cx - sx / 2, cy + sy / 2 - 0.18, 0.45), (cx + sx / 2, cy + sy / 2, 0.85),
                         material, FURNITURE)
            else:
                self.box((cx + sx / 2 - 0.18, cy - sy / 2, 0.45), (cx + sx / 2, cy + sy / 2, 0.85),
                         material, FURNITURE)

    def light(self, x, y, intensity=1.0) -> None:
        self.lights.append(Light(np.array([x, y, self.ceiling_height - 0.05], np.float32),
                                 float(intensity)))

    def clear_path(self, path: np.ndarray, loop: bool, clearance: float) -> None:
        """Drop furniture and clutter within ``clearance`` of the robot's path."""
        pts = np.concatenate([path, path[:1]]) if loop else path
        samples = [pts[0]]
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            n = max(2, int(np.linalg.norm(b - a) / 0.1))
            samples.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
        q = np.vstack(samples)
        movable = (FURNITURE, OTHER)

        def box_ok(lo, hi) -> bool:
            dx = np.maximum(np.maximum(lo[0] - q[:, 0], q[:, 0] - hi[0]), 0)
            dy = np.maximum(np.maximum(lo[1] - q[:, 1], q[:, 1] - hi[1]), 0)
            return bool(np.hypot(dx, dy).min() > clearance)

        drop = {g for b, g in zip(self.boxes, self.groups["box"], strict=True)
                if b[3] in movable and not box_ok(b[0], b[1])}
        drop |= {g for c, g in zip(self.cyls, self.groups["cyl"], strict=True)
                 if c[2] in movable and
                 np.hypot(q[:, 0] - c[0][0], q[:, 1] - c[0][1]).min() - c[0][2] <= clearance}
        keep_b = [i for i, g in enumerate(self.groups["box"]) if g not in drop]
        keep_c = [i for i, g in enumerate(self.groups["cyl"]) if g not in drop]
        self.boxes = [self.boxes[i] for i in keep_b]
        self.cyls = [self.cyls[i] for i in keep_c]
        self.groups = {"box": [self.groups["box"][i] for i in keep_b],
                       "cyl": [self.groups["cyl"][i] for i in keep_c]}

    def build(self, path, loop: bool, bounds, clearance: float | None = 0.45) -> Scene:
        """The scene; furniture and clutter within ``clearance`` of ``path`` are dropped
        first (None: nothing is, for scenes that put obstacles in the path on purpose)."""
        path = np.array(path, np.float32).reshape(-1, 2)
        if clearance is not None:
            self.clear_path(path, loop, clearance)

        def arr(xs, dim):
            return np.array(xs, np.float32).reshape(-1, dim)

        return Scene(
            name=self.name,
            box_min=arr([b[0] for b in self.boxes], 3), box_max=arr([b[1] for b in self.boxes], 3),
            box_material=np.array([TABLE.id(b[2]) for b in self.boxes], np.int16),
            box_class=np.array([b[3] for b in self.boxes], np.uint8),
            cyl=arr([c[0] for c in self.cyls], 5),
            cyl_material=np.array([TABLE.id(c[1]) for c in self.cyls], np.int16),
            cyl_class=np.array([c[2] for c in self.cyls], np.uint8),
            floor_material=TABLE.id(self.floor), ceiling_height=self.ceiling_height,
            ceiling_material=TABLE.id(self.ceiling), lights=self.lights,
            pedestrians=self.pedestrians, path=path,
            loop=loop, bounds=tuple(float(b) for b in bounds))
