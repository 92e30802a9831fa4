# LiDAR + ToF + learned depth in the ToF's holes: the paper's system.
use_lidar: true
use_tof: true
use_learned: true
