# The ToF camera alone.
use_lidar: false
use_tof: true
use_learned: false
