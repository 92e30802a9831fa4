# The corridor costmap ablation (paper, Table "Offline corridor costmap ablation"): LiDAR +
# ToF with the paper's fixed 0.09 m inflation.
use_lidar: true
use_tof: true
use_learned: false
costmap:
  inflation_radius: 0.09
