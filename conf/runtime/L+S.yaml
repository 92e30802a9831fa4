# LiDAR + ToF: the hardware sensors, no learned depth.
use_lidar: true
use_tof: true
use_learned: false
