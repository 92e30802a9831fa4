# The depth source alone builds the costmap: learned depth, no LiDAR and no ToF pixels (the
# ToF still calibrates the scale). distill sim's default, as the paper's closed loop.
use_lidar: false
use_tof: false
use_learned: true
