# Corridor ablation A4: LiDAR + learned depth only (no hardware depth), corridor-width
# inflation.
use_lidar: true
use_tof: false
use_learned: true
costmap:
  corridor_inflation: true
