# Corridor ablation A2: L+D with the fixed 0.09 m inflation.
use_lidar: true
use_tof: true
use_learned: true
costmap:
  inflation_radius: 0.09
