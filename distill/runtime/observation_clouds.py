"""The depth observations as Nav2's observation sources expect them: a marking cloud and a
clearing cloud (issue 23, "Nav2 gets what our costmap marks").

A robot wires Nav2's own obstacle layer (or STVL) to the node's clouds, so those clouds must
say what this frame's update of :class:`~distill.runtime.costmap.RollingCostmap` did:

* **marking**: the depth points that marked a cell. They passed every safeguard (the pixel
  drops, the floor-plane test, persistence), lie closer than ``obstacle_max_range`` to the
  camera and inside the window, and their cell is not under the robot's footprint (which the
  costmap frees after marking, as Nav2's footprint clearing does). Every one of them lands
  on a lethal cell of the same frame's costmap. A learned point still waiting for
  persistence is not in it: it only clears.
* **clearing**: every depth point whose ray cleared, as it is: the costmap clips rays by
  Nav2's rules (onto the window's edge, ``raytrace_max_range`` in cells), so a Nav2 layer
  with the same ``raytrace_max_range`` (:mod:`distill.runtime.nav2_params`) traces the same
  cells from it. Empty without ``depth_clearing``.
* **kept**: the marking points of a class no ray clears (``costmap.keep_classes``: the
  panes of ``safeguards.glass_keep``), for a Nav2 layer of their own that marks and never
  clears, as the costmap keeps them.

Both are in the base frame here; the node and the bag sink publish them in the depth
camera's frame (:func:`in_camera_frame`), whose origin is the rays' origin, so Nav2's
observation buffer takes the right sensor origin from TF without a ``sensor_frame``.
Imports numpy only (onboard runtime).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from distill.runtime.costmap import LETHAL, RollingCostmap
from distill.runtime.fuse import SOURCE_LEARNED
from distill.runtime.safeguards import MarkPersistence


@dataclass
class ObservationClouds:
    marking: np.ndarray      # (N, 3) float32, base frame: points that marked this update
    clearing: np.ndarray     # (M, 3) float32, base frame: the points whose rays cleared
    under_footprint: int     # marking points left out: their cell is under the footprint
    kept: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
                             # (K, 3) the marking points of keep_classes


def observation_clouds(cloud: np.ndarray, world: np.ndarray, source: np.ndarray | None,
                       classes: np.ndarray | None, origin_xy: np.ndarray,
                       costmap: RollingCostmap, persistence: MarkPersistence | None,
                       clearing: bool) -> ObservationClouds:
    """The marking, clearing and kept clouds of one update, called after
    :meth:`RollingCostmap.update`. ``cloud`` (N, 3) base-frame depth points, ``world`` (N, 2)
    the same in the world, ``source`` their SOURCE_* codes, ``classes`` their class ids (or
    None), ``origin_xy`` the camera (the rays' origin) in the world, ``persistence`` the
    pipeline's (already updated for this frame), ``clearing`` whether depth rays clear
    (``depth_clearing``)."""
    cloud = np.asarray(cloud, np.float32).reshape(-1, 3)
    world = np.asarray(world, np.float64).reshape(-1, 2)
    finite = np.isfinite(world).all(1) & np.isfinite(cloud).all(1)
    cfg = costmap.config
    rows, cols, inside = costmap.world_to_cell(world)
    d = world - np.asarray(origin_xy, np.float64).reshape(1, 2)
    with np.errstate(over="ignore", invalid="ignore"):
        near = finite & (d[:, 0] ** 2 + d[:, 1] ** 2 < cfg.obstacle_max_range ** 2)
    ok = np.ones(len(cloud), bool)
    if persistence is not None and source is not None:
        learned = (np.asarray(source) == SOURCE_LEARNED) & inside
        ok[learned] = persistence.accepted(rows[learned], cols[learned])
    marked = near & inside & ok
    lethal = np.zeros(len(cloud), bool)
    lethal[marked] = costmap.layer[rows[marked], cols[marked]] == LETHAL
    under = marked & ~lethal   # marked, then freed by the footprint clearing
    marking = cloud[marked & lethal]
    ends = cloud[finite] if clearing else np.zeros((0, 3), np.float32)
    kept = np.zeros((0, 3), np.float32)
    if cfg.keep_classes and classes is not None:
        kept = cloud[marked & lethal & np.isin(np.asarray(classes), cfg.keep_classes)]
    return ObservationClouds(marking, ends, int(under.sum()), kept)


def in_camera_frame(points_base: np.ndarray, T_base_camera: np.ndarray) -> np.ndarray:
    """Base-frame points (N, 3) in the camera frame of ``T_base_camera`` (camera -> base)."""
    T = np.asarray(T_base_camera, np.float64)
    p = np.asarray(points_base, np.float64).reshape(-1, 3) - T[:3, 3]
    return (p @ T[:3, :3]).astype(np.float32)
