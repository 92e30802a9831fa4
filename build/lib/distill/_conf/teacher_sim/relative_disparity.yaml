# Simulated monocular teacher, Depth Anything V2-like relative disparity
# (distill/data/synthetic/teacher.py: TeacherSimConfig). raw = s / d_err + t, t = s * U(shift).
kind: relative_disparity
scale_min: 2.0               # per-frame scale, log-uniform
scale_max: 20.0
shift_min: 0.0               # shift in 1/m (times s)
shift_max: 0.3
error_amplitude: 0.07
error_grids: [2, 4]
edge_threshold: 0.1
edge_blur: 0.008
glass_mistake_prob: 0.5
glass_blend_min: 0.5
glass_blend_max: 1.0
far_depth: 20.0
min_depth: 0.05
