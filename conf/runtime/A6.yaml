# Corridor ablation A6: LiDAR + learned depth only, class-aware inflation as A5.
use_lidar: true
use_tof: false
use_learned: true
class_aware: true
costmap:
  class_radii: {wall: 0.15, person: 0.35, furniture: 0.20, glass: 0.25, other: 0.15}
  inflation_radius: 0.15
