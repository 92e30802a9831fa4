# LiDAR alone: the 2D scan marks and clears (the reference every table compares with).
use_lidar: true
use_tof: false
use_learned: false
