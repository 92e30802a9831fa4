# Simulated monocular teacher, DA3-like relative depth
# (distill/data/synthetic/teacher.py: TeacherSimConfig). raw = s * d_err.
kind: relative_depth
scale_min: 0.3               # per-frame scale, log-uniform
scale_max: 3.0
shift_min: 0.0               # unused for relative_depth
shift_max: 0.0
error_amplitude: 0.07        # log-std of the smooth multiplicative error field
error_grids: [2, 4]          # rows of the coarse random grids (columns follow W / H)
edge_threshold: 0.1          # log-depth jump over 3x3 marking an edge
edge_blur: 0.008             # edge blur sigma, fraction of image width
glass_mistake_prob: 0.5      # per glass object: predict towards the behind surface
glass_blend_min: 0.5
glass_blend_max: 1.0
far_depth: 20.0              # m, depth given to misses
min_depth: 0.05              # m
