# Distillation loss, paper eq. 4 (distill.losses.objective.LossConfig; unknown keys are errors):
# L = 0.5 exp(-s_d) berHu + exp(-s_s) CE + 0.5 s_d + 0.5 s_s + lambda_smooth * smooth
berhu_threshold: 0.2   # berHu switch point c = berhu_threshold * max|pred - target| per batch
lambda_smooth: 0.1     # lambda_e: weight of the edge-aware smoothness term
class_weights: null    # 6 CE weights (floor, wall, person, furniture, glass, other) or null
log_var_min: -2.0      # Kendall log-variances s = log sigma^2 are kept within [min, max]
log_var_max: 2.0
kendall: true          # false: fixed weights below (ablations)
depth_weight: 1.0      # kendall=false only: depth_weight * berHu + seg_weight * CE + ...
seg_weight: 1.0
lambda_uncertainty: 1.0  # model.uncertainty only: weight of the log_b head's heteroscedastic berHu
