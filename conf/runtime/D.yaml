# ToF + learned depth, no LiDAR.
use_lidar: false
use_tof: true
use_learned: true
