# L+D with dynamic inflation: people (the moving obstacles) get a wider radius, the rest
# keeps the default (the paper's L+D+dyn; its exact rule is not given: this is ours; 0.8 m:
# room for a walking person's next second).
use_lidar: true
use_tof: true
use_learned: true
class_aware: true
costmap:
  class_radii: {person: 0.8}
