"""The synthetic world: one scene instance, a robot trajectory and every simulated sensor.

``SyntheticWorld.frame(i)`` renders frame ``i`` at the configured frame rate: RGB, true depth,
the ToF camera (registered to the RGB) with its confidence, the simulated teacher, the six
semantic classes, the LiDAR scan, the robot pose and the moving objects. Each sensor draws
from its own random stream seeded by (seed, sequence, frame, sensor), so any frame can be
rendered alone, in any process, and comes out identical.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from distill.config import to_dataclass
from distill.core.errors import InputError
from distill.data.framestore import Camera, Lidar
from distill.data.synthetic import rig as rig_mod
from distill.data.synthetic.lidar import simulate_scan
from distill.data.synthetic.rgb import RgbConfig, render_rgb
from distill.data.synthetic.scene import Scene
from distill.data.synthetic.scenes import SCENES
from distill.data.synthetic.surface import View
from distill.data.synthetic.teacher import SimulatedTeacher, TeacherSimConfig
from distill.data.synthetic.tof import TofConfig, TofResult, simulate_tof
from distill.data.synthetic.trajectory import TrajectoryConfig, poses
from distill.data.synthetic.view import render_view

_STREAM_RGB, _STREAM_TOF, _STREAM_TEACHER, _STREAM_LIDAR = range(4)


@dataclass
class WorldConfig:
    scene: str = "corridor"
    scene_params: dict[str, Any] = field(default_factory=dict)
    rig: rig_mod.RigConfig = field(default_factory=rig_mod.RigConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    tof: TofConfig = field(default_factory=TofConfig)
    rgb: RgbConfig = field(default_factory=RgbConfig)
    teacher: TeacherSimConfig = field(default_factory=TeacherSimConfig)
    fps: float = 30.0
    ambient: float = 0.25
    band: tuple[float, float] = (0.05, 2.0)
    person_clearance: float = 0.6  # pedestrians step aside to keep this far from the robot


def world_config(cfg: Any) -> WorldConfig:
    """Build a :class:`WorldConfig` from the composed ``synth`` config (or a plain dict)."""
    get = cfg.get
    scene = get("scene") or {}
    name = scene.get("name", "corridor")
    if name not in SCENES:
        raise InputError(f"scene.name: unknown scene {name!r}; known: {sorted(SCENES)}")
    params = {k: v for k, v in dict(scene).items() if k != "name"}
    to_dataclass(SCENES[name][0], params, f"scene ({name})")
    return WorldConfig(
        scene=name, scene_params=params,
        rig=to_dataclass(rig_mod.RigConfig, get("rig"), "rig"),
        trajectory=to_dataclass(TrajectoryConfig, get("trajectory"), "trajectory"),
        tof=to_dataclass(TofConfig, get("tof"), "tof"),
        rgb=to_dataclass(RgbConfig, get("rgb"), "rgb"),
        teacher=to_dataclass(TeacherSimConfig, get("teacher_sim"), "teacher_sim"),
        fps=float(get("fps", 30.0)), ambient=float(get("ambient", 0.25)),
        band=tuple(get("band", (0.05, 2.0))),
        person_clearance=float(get("person_clearance", 0.6)),
    )


def build_scene(cfg: WorldConfig, seed: int, seq_index: int) -> Scene:
    scene_cls, make = SCENES[cfg.scene]
    params = to_dataclass(scene_cls, _tuples(cfg.scene_params), f"scene ({cfg.scene})")
    return make(params, np.random.default_rng([seed, seq_index, 7919]))


def _tuples(d: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


@dataclass
class SynthFrame:
    """One rendered frame: the frame-store modalities plus what only the simulator knows."""

    index: int
    stamp_ns: int
    pose: tuple[float, float, float]
    rgb: np.ndarray
    gt: np.ndarray  # true z-depth, metres (0 where nothing is hit)
    tof: TofResult
    teacher: np.ndarray
    seg: np.ndarray
    scan: np.ndarray
    scan_class: np.ndarray
    normal: np.ndarray  # (H, W, 3) true normals in the camera optical frame, 0 = no surface
    material: np.ndarray  # (H, W) uint8 material ids, 255 = no surface
    moving: list[tuple[int, int, tuple[float, ...]]]
    view: View


class SyntheticWorld:
    """A scene instance driven through by the robot; frames render independently."""

    def __init__(self, cfg: WorldConfig, seed: int = 0, seq_index: int = 0,
                 num_frames: int | None = None):
        self.cfg, self.seed, self.seq_index = cfg, int(seed), int(seq_index)
        self.scene = build_scene(cfg, self.seed, self.seq_index)
        self.camera: Camera = rig_mod.camera(cfg.rig)
        self.lidar: Lidar = rig_mod.lidar(cfg.rig)
        self.T_base_camera = rig_mod.T_base_camera(cfg.rig)
        self._rays = rig_mod.pixel_rays(self.camera)
        self._teacher = SimulatedTeacher(cfg.teacher)
        self._traj_rng_seed = [self.seed, self.seq_index, 104729]
        self._pose_cache: dict[int, tuple[float, float, float]] = {}
        self.last_cast_s = 0.0  # seconds the last frame spent ray casting (benchmarks)

    def pose(self, index: int) -> tuple[float, float, float]:
        if index not in self._pose_cache:
            t = np.array([index / self.cfg.fps])
            p = poses(self.scene.path, self.scene.loop, t, self.cfg.trajectory,
                      np.random.default_rng(self._traj_rng_seed))[0]
            self._pose_cache[index] = (float(p[0]), float(p[1]), float(p[2]))
        return self._pose_cache[index]

    def _rng(self, index: int, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.seq_index, index, stream])

    def frame(self, index: int) -> SynthFrame:
        """Frame ``index`` of the trajectory, at ``index / fps`` seconds."""
        return self.render(index, index / self.cfg.fps, self.pose(index))

    def render(self, index: int, t: float, pose: tuple[float, float, float]) -> SynthFrame:
        """Every sensor with the robot at ``pose`` (x, y, yaw) at time ``t``: what the
        closed-loop simulation needs, where the robot goes where its controller takes it.
        ``index`` seeds the sensor noise."""
        x, y, yaw = (float(v) for v in pose)
        T_wb = rig_mod.T_world_base(x, y, yaw)
        prims = self.scene.primitives(t, (x, y), self.cfg.person_clearance)
        t0 = time.perf_counter()
        view = render_view(prims, self.camera, T_wb @ self.T_base_camera, self._rays,
                           self.scene.lights, self.cfg.ambient, index, t)
        self.last_cast_s = time.perf_counter() - t0
        gt = np.where(np.isfinite(view.primary.depth), view.primary.depth, 0).astype(np.float32)
        seg = view.primary.cls.copy()
        hit = view.primary.hit
        R_wc = (T_wb @ self.T_base_camera)[:3, :3].astype(np.float32)
        normal = np.where(hit[..., None], view.primary.normal @ R_wc, 0).astype(np.float32)
        material = np.where(hit, view.primary.material, 255).astype(np.uint8)
        tof = simulate_tof(view, self.cfg.tof, self._rng(index, _STREAM_TOF))
        rgb = render_rgb(view, self.cfg.rgb, self._rng(index, _STREAM_RGB))
        teacher = self._teacher(view, self._rng(index, _STREAM_TEACHER))
        scan, scan_cls = simulate_scan(prims, self.lidar, T_wb @ self.lidar.T_base_lidar,
                                       self.cfg.rig, self._rng(index, _STREAM_LIDAR))
        return SynthFrame(index=index, stamp_ns=int(round(t * 1e9)), pose=(x, y, yaw), rgb=rgb,
                          gt=gt, tof=tof, teacher=teacher, seg=seg, scan=scan,
                          scan_class=scan_cls, normal=normal, material=material,
                          moving=self.scene.moving_objects(t, (x, y), self.cfg.person_clearance),
                          view=view)
