# Corridor ablation A1: LiDAR + ToF, corridor-width inflation.
use_lidar: true
use_tof: true
use_learned: false
costmap:
  corridor_inflation: true
