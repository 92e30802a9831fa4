# Corridor ablation A3: L+D, corridor-width inflation.
use_lidar: true
use_tof: true
use_learned: true
costmap:
  corridor_inflation: true
