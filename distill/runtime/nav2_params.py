"""A Nav2 params file that wires the node's clouds into ``nav2_costmap_2d``'s obstacle layers.

The local costmap it describes is the one :class:`~distill.runtime.costmap.RollingCostmap`
keeps, built by Nav2 from what the robot publishes:

* ``scan_layer``: an ``ObstacleLayer`` on the LiDAR's ``LaserScan`` (marking and clearing,
  ``inf_is_valid``), with the costmap's ``obstacle_max_range`` and ``raytrace_max_range``;
* ``depth_layer``: an ``ObstacleLayer`` on the node's two clouds
  (:mod:`distill.runtime.observation_clouds`): ``~/obstacles`` marks (``marking: true,
  clearing: false``), ``~/clearing`` clears (``marking: false, clearing: true``) with the
  costmap's ``raytrace_max_range``, as the costmap clips its rays by Nav2's rules. The node
  already applied the marking range (in the plane; Nav2's test is 3D from the camera), so
  this layer's ``obstacle_max_range`` is set longer than the costmap's and its height band a
  centimetre wider than the cloud's: Nav2 then drops nothing the node kept. The layer is
  apart from the scan's, as each sensor clears only its own marks in the costmap
  (``costmap.lidar_clears_depth: false``, the default);
* ``kept_layer`` (with ``safeguards.glass_keep``): an ``ObstacleLayer`` on ``~/kept``,
  marking only, so no ray clears the panes' marks, as in the costmap;
* ``inflation_layer``: Nav2's ``InflationLayer`` with the costmap's radius and scale.

Run ``python -m distill.runtime.nav2_params --config L+D > nav2_local_costmap.yaml`` (the
shipped ``conf/nav2/local_costmap.yaml`` is this output for ``L+D``) and pass it to Nav2's
bringup with ``params_file:=``. Only the standard library and the pipeline's configuration.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import yaml

NODE = "distill_fusion"   # the node's name: ~/obstacles is /distill_fusion/obstacles
HEIGHT_SLACK = 0.01       # m: the depth layer's height band is this much wider than the cloud's
RANGE_SLACK = 0.5         # m: the depth layer's marking range is this much longer (3D vs plane)


def nav2_params(cfg: Any, scan_topic: str = "/scan", node: str = NODE) -> dict[str, Any]:
    """The ``local_costmap`` parameters for a :class:`~distill.runtime.pipeline.PipelineConfig`
    (``cfg.costmap``, ``cfg.cloud``, ``cfg.use_lidar``, ``cfg.use_tof or cfg.use_learned``)."""
    cm, cloud = cfg.costmap, cfg.cloud
    width, height = cm.width_cells * cm.resolution, cm.height_cells * cm.resolution
    if abs(width - round(width)) > 1e-9 or abs(height - round(height)) > 1e-9:
        raise ValueError(f"Nav2's rolling window takes whole metres; the costmap is "
                         f"{width:g} x {height:g} m (costmap.width_cells x resolution)")
    if cm.class_radii or cm.corridor_inflation:
        raise ValueError("class-aware and corridor-width inflation are our own layers; "
                         "Nav2's InflationLayer has one radius (use a configuration "
                         "without class_radii and corridor_inflation)")
    if abs(cm.inscribed_radius - cm.footprint_radius) > 1e-9:
        raise ValueError(f"Nav2 takes the inscribed radius from the footprint: "
                         f"costmap.inscribed_radius ({cm.inscribed_radius}) must equal "
                         f"costmap.footprint_radius ({cm.footprint_radius})")
    plugins: list[str] = []
    p: dict[str, Any] = {
        "update_frequency": 5.0, "publish_frequency": 2.0, "global_frame": "odom",
        "robot_base_frame": "base_link", "rolling_window": True, "width": int(round(width)),
        "height": int(round(height)), "resolution": float(cm.resolution),
        "robot_radius": float(cm.footprint_radius), "footprint_padding": 0.0,
        "track_unknown_space": bool(cm.track_unknown), "plugins": plugins}
    if cfg.use_lidar:
        plugins.append("scan_layer")
        p["scan_layer"] = {
            "plugin": "nav2_costmap_2d::ObstacleLayer", "enabled": True,
            "footprint_clearing_enabled": True, "combination_method": 1,
            "observation_sources": "scan",
            "scan": {"topic": scan_topic, "data_type": "LaserScan", "marking": True,
                     "clearing": True, "inf_is_valid": True,
                     "obstacle_max_range": float(cm.obstacle_max_range),
                     "raytrace_max_range": float(cm.raytrace_max_range),
                     "min_obstacle_height": 0.0, "max_obstacle_height": 2.0}}
    if cfg.use_tof or cfg.use_learned:
        if cm.lidar_clears_depth and cfg.use_lidar:
            raise ValueError("costmap.lidar_clears_depth: true is one layer that every ray "
                             "clears; the params file has the depth layer apart (false)")
        lo, hi = float(cloud.z_min) - HEIGHT_SLACK, float(cloud.z_max) + HEIGHT_SLACK
        band = {"min_obstacle_height": lo, "max_obstacle_height": hi}
        reach = float(cm.raytrace_max_range)
        # the marking test is in 3D from the camera: longer than any point the node marked
        mark_reach = math.hypot(float(cm.obstacle_max_range), hi - lo) + RANGE_SLACK
        def source(topic: str, marking: bool) -> dict[str, Any]:
            """One PointCloud2 observation source on the node's ``topic``."""
            return {"topic": f"/{node}/{topic}", "data_type": "PointCloud2",
                    "marking": marking, "clearing": not marking,
                    "obstacle_max_range": round(mark_reach, 3),
                    "raytrace_max_range": reach, **band}

        def layer(sources: dict[str, dict[str, Any]]) -> dict[str, Any]:
            """An ObstacleLayer over the depth cloud's height band with these sources."""
            return {"plugin": "nav2_costmap_2d::ObstacleLayer", "enabled": True,
                    "footprint_clearing_enabled": True, "combination_method": 1, **band,
                    "observation_sources": " ".join(sources), **sources}

        plugins.append("depth_layer")
        p["depth_layer"] = layer({"depth_marking": source("obstacles", True),
                                  "depth_clearing": source("clearing", False)})
        if cfg.use_learned and cfg.safeguards.glass_keep:
            plugins.append("kept_layer")   # marks only: no ray clears the panes' marks
            p["kept_layer"] = layer({"kept": source("kept", True)})
    plugins.append("inflation_layer")
    p["inflation_layer"] = {"plugin": "nav2_costmap_2d::InflationLayer",
                            "inflation_radius": float(max(cm.inflation_radius,
                                                          cm.inscribed_radius)),
                            "cost_scaling_factor": float(cm.cost_scaling_factor),
                            "inflate_unknown": True}
    return {"local_costmap": {"local_costmap": {"ros__parameters": p}}}


HEADER = """\
# Nav2 local costmap fed by the distill_fusion node (generated by
# `python -m distill.runtime.nav2_params --config {config}`; docs/runtime.md, "Nav2").
# scan_layer: the LiDAR as Nav2 reads it. depth_layer: the node's marking cloud
# (~/obstacles) and clearing cloud (~/clearing), published in the depth camera's frame.
# The depth layer's marking range and height band are wider than the costmap's on purpose:
# the node already applied them, so Nav2 drops nothing the node kept.
"""


def main(argv: list[str] | None = None) -> int:
    from distill.runtime.pipeline import named_config

    ap = argparse.ArgumentParser(
        prog="python -m distill.runtime.nav2_params",
        description="Print a Nav2 params file whose local costmap is built from the "
                    "distill_fusion node's marking and clearing clouds and the LiDAR.")
    ap.add_argument("--config", default="L+D", help="runtime configuration (default L+D)")
    ap.add_argument("--scan-topic", default="/scan", help="the LiDAR's LaserScan topic")
    ap.add_argument("--node", default=NODE, help="the fusion node's name (topic prefix)")
    a = ap.parse_args(argv)
    try:
        params = nav2_params(named_config(a.config), a.scan_topic, a.node)
    except ValueError as e:
        print(f"nav2_params: {e}", file=sys.stderr)
        return 2
    sys.stdout.write(HEADER.format(config=a.config)
                     + yaml.safe_dump(params, sort_keys=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
