"""The frames that ``distill run`` replays, and the label backend.

A source gives, per frame, the :class:`~distill.runtime.pipeline.RuntimeFrame`, the teacher's
raw label (or None) and the moving objects (or None), and with ``with_gt`` the true depth:
one sequence of a frame store (:class:`StoreSource`; truth where the store has ``map.yaml`` +
``dynamic.csv``), a ROS bag (:class:`BagSource`; no truth, no teacher), the synthetic world
rendered live (:class:`SyntheticSource`; truth: the scene itself) or frames held in memory
(:class:`FrameListSource`). :class:`LabelBackend` is ``backend=labels``: the store's own
teacher labels as the depth model (the paper's DA3 path, calibrated per frame).

Split off :mod:`distill.eval.replay` (which re-exports every name here) to keep each module
readable in one sitting.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from distill.core.errors import InputError
from distill.data.framestore import FrameStore
from distill.eval.truth import SceneTruth
from distill.runtime.backend import Inference
from distill.runtime.pipeline import LidarSpec, RuntimeFrame


class LabelBackend:
    """The store's teacher labels as the depth model (set ``current`` per frame)."""

    name = "labels"

    def __init__(self, kind: str):
        self.kind = kind
        self.current: np.ndarray | None = None

    def infer(self, rgb: np.ndarray) -> Inference:
        if self.current is None:
            raise InputError("backend=labels: the frame has no teacher label")
        return Inference(np.asarray(self.current, np.float32), self.kind, None, 0.0)


class StoreSource:
    """Frames of one sequence of a frame store (truth: its map.yaml and dynamic.csv)."""

    def __init__(self, path: str | Path, seq: str | None = None,
                 max_frames: int | None = None):
        self.store = FrameStore(path)
        self.seq = seq or self.store.sequences[0]
        if self.seq not in self.store.sequences:
            raise InputError(f"seq={self.seq}: not in {self.store.root} (sequences "
                             f"{self.store.sequences})")
        self.max_frames = max_frames
        self.name = f"{self.store.root} / {self.seq}"
        self.teacher_kind = self.store.meta.teacher_kind
        # why the LiDAR cannot be replayed from this store (None: it can)
        self.no_lidar = None
        if not self.store.has("scan"):
            self.no_lidar = f"{self.store.root} has no LiDAR scans (no 'scan' modality)"
        elif self.store.meta.lidar is None:
            self.no_lidar = (f"{self.store.root / 'dataset.yaml'} has scans but no lidar block "
                             f"(beam angles, range limits, T_base_lidar; docs/frame_store.md)")
        self.truth_map = None
        self.dynamic: dict[int, np.ndarray] = {}
        if (self.store.root / self.seq / "map.yaml").is_file():
            from distill.data.true_occupancy import read_dynamic

            self.truth_map = self.store.read_map(self.seq)
            dyn = self.store.root / self.seq / "dynamic.csv"
            self.dynamic = read_dynamic(dyn) if dyn.is_file() else {}

    def frames(self, with_gt: bool = False):
        """(RuntimeFrame, teacher raw or None, moving objects (N, 7) or None) per frame, and
        with ``with_gt`` the true depth (metres, 0 = none; None when the store has none)."""
        from distill.data.framestore import FrameRef

        store, meta = self.store, self.store.meta
        spec = _lidar_spec(meta.lidar)
        mods = tuple(m for m in ("rgb", "tof", "conf", "scan", "teacher", "seg")
                     + (("gt",) if with_gt else ()) if store.has(m))
        for info in store.frame_infos(self.seq)[:self.max_frames]:
            fr = store.read(FrameRef(self.seq, info.index), mods)
            if fr.pose is None:
                raise InputError(f"{store.root}/{self.seq}: frame {info.index} has no pose; "
                                 f"the costmap needs the robot pose (frames.csv x, y, yaw)")
            out = (RuntimeFrame(fr.stamp_ns * 1e-9, fr.pose, meta.camera.K,
                                meta.T_base_camera, fr.rgb, fr.tof, fr.conf, fr.scan, spec,
                                fr.seg), fr.teacher, self.dynamic.get(info.index))
            yield (*out, fr.gt) if with_gt else out


def _lidar_spec(lid: Any) -> LidarSpec | None:
    """The runtime's LiDAR description from a store's ``Lidar`` (None: no LiDAR)."""
    return None if lid is None else LidarSpec(lid.angle_min, lid.angle_increment,
                                              lid.range_min, lid.range_max, lid.T_base_lidar)


class BagSource:
    """A ROS bag replayed directly, with the converters' topic mapping and synchronisation
    (:class:`distill.data.convert.rosbag.BagFrames`); a bag has no truth and no teacher."""

    def __init__(self, bag: Any, options: Any, max_frames: int | None = None):
        if not (options.topics.odom or options.tf_chain):
            raise InputError("rosbag: the costmap needs the robot pose: set rosbag.topics.odom "
                             "or rosbag.tf_chain (e.g. [odom, base_link])")
        self.bag, self.options = bag, options
        self.max_frames = max_frames
        first = bag if isinstance(bag, str | Path) else bag[0]
        self.name = f"rosbag {first}"
        self.teacher_kind = None
        self.truth_map = None
        self.dynamic: dict[int, np.ndarray] = {}

    def frames(self):
        """The bag is opened here (two passes), and closed when the frames end or stop."""
        from distill.data.convert.rosbag import BagFrames

        with BagFrames(self.bag, self.options) as bf:
            meta = bf.meta
            spec = _lidar_spec(meta.lidar)
            for n, (fi, frame, arr) in enumerate(bf.frames()):
                if self.max_frames is not None and n >= self.max_frames:
                    break
                if frame["pose"] is None:
                    raise InputError(f"{self.name}: frame {fi} has no pose within "
                                     f"rosbag.max_skew_ms.pose")
                yield (RuntimeFrame(frame["stamp"] * 1e-9, frame["pose"], meta.camera.K,
                                    meta.T_base_camera, arr["rgb"], arr["tof"], arr["conf"],
                                    arr.get("scan"), spec), None, None)


class SyntheticSource:
    """The synthetic world rendered live, frame by frame (truth: the scene itself)."""

    def __init__(self, scene: str, frames: int = 90, seed: int = 0,
                 size: tuple[int, int] | None = None, start: int = 0,
                 poses: list[tuple[float, tuple[float, float, float]]] | None = None,
                 scene_overrides: tuple[str, ...] = ()):
        """``poses`` ((t, (x, y, yaw)) per frame, e.g. a closed-loop drive) replace the
        scene's synthetic trajectory, which never leaves the path (a hazard route's path
        runs through its hazards); ``scene_overrides`` are ``scene.*`` overrides
        (``scene.layout_seed=3``)."""
        from distill.config import compose
        from distill.data.synthetic.world import SyntheticWorld, world_config

        over = [f"scene={scene}", "out=live", *scene_overrides]
        if size is not None:
            over += [f"rig.height={int(size[0])}", f"rig.width={int(size[1])}"]
        wc = world_config(compose("synth", over))
        self.world = SyntheticWorld(wc, seed=seed)
        self.poses = None if poses is None else list(poses)[start:start + int(frames)]
        self.n, self.start = int(frames) if poses is None else len(self.poses), int(start)
        if self.n < 1 or self.start < 0:
            raise InputError(f"synthetic: frames must be >= 1 and start >= 0, got {frames}, "
                             f"{start}")
        self.name = f"synthetic {scene} (seed {seed})"
        self.teacher_kind = wc.teacher.kind
        # the scene knows its glass and what crosses the LiDAR's scan plane
        self.scene_truth = SceneTruth.from_scene(self.world.scene, wc.band,
                                                 self.world.lidar.height)
        self.truth_map = self.scene_truth.band

    def frames(self, with_gt: bool = False):
        """As :meth:`StoreSource.frames` (the true depth is the render's)."""
        w, lid = self.world, self.world.lidar
        spec = LidarSpec(lid.angle_min, lid.angle_increment, lid.range_min, lid.range_max,
                         lid.T_base_lidar)
        for i in range(self.start, self.start + self.n):
            f = w.frame(i) if self.poses is None else w.render(i, *self.poses[i - self.start])
            moving = np.array([[obj, cls, *c] for obj, cls, c in f.moving], np.float64) \
                if f.moving else None
            out = (RuntimeFrame(f.stamp_ns * 1e-9, f.pose, w.camera.K, w.T_base_camera,
                                f.rgb, f.tof.depth, f.tof.conf, f.scan, spec, f.seg),
                   f.teacher, moving)
            self.view, self.index = f.view, i   # the render, for a simulated detector
            yield (*out, f.gt) if with_gt else out


class FrameListSource:
    """A source's frames held in memory, replayed as often as needed (a benchmark renders a
    live scene once and replays it through many pipelines). ``frames`` are the tuples that
    the source yields with ``with_gt=True``: (RuntimeFrame, teacher, moving, true depth).
    The pipelines only read the frames, so every replay sees the same arrays."""

    def __init__(self, frames: list[tuple], name: str, truth_map: Any = None,
                 scene_truth: SceneTruth | None = None, teacher_kind: str | None = None):
        self.cached = list(frames)
        self.name, self.truth_map, self.teacher_kind = name, truth_map, teacher_kind
        self.scene_truth = scene_truth
        self.dynamic: dict[int, np.ndarray] = {}

    @classmethod
    def of(cls, source: Any) -> FrameListSource:
        """Every frame of ``source`` (with the true depth where it has truth), read once."""
        with_gt = source.truth_map is not None
        frames = [tuple(f) if with_gt else (*f, None)
                  for f in (source.frames(with_gt=True) if with_gt else source.frames())]
        return cls(frames, source.name, source.truth_map, getattr(source, "scene_truth", None),
                   source.teacher_kind)

    def __len__(self) -> int:
        return len(self.cached)

    def frames(self, with_gt: bool = False):
        for f in self.cached:
            yield f if with_gt else f[:3]


def _length(source: Any) -> int | None:
    """How many frames ``source`` will give, where it knows (a bag does not)."""
    if isinstance(source, StoreSource):
        return len(source.store.frame_infos(source.seq)[:source.max_frames])
    if isinstance(source, SyntheticSource):
        return source.n
    if isinstance(source, FrameListSource):
        return len(source)
    return source.max_frames if isinstance(source, BagSource) else None
