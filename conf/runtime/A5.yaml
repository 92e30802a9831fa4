# Corridor ablation A5: L+D with class-aware inflation in the paper's order (person > glass
# > furniture > wall); unlabelled cells take the wall's radius.
use_lidar: true
use_tof: true
use_learned: true
class_aware: true
costmap:
  class_radii: {wall: 0.15, person: 0.35, furniture: 0.20, glass: 0.25, other: 0.15}
  inflation_radius: 0.15
