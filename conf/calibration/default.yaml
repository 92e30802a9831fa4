# Scale calibration (distill/runtime/calibrate.py: CalibrationConfig; keys == fields).
rule: median             # median (paper eq. 1) | lsq | robust
kind: metric_depth       # the model's output kind (the backend's declared kind replaces it)
eps: 1.0e-3              # predictions <= eps are not used (eq. 1)
max_samples: 20000
min_coverage: 0.05       # valid ToF fraction below which the scale is held
max_hold_s: 1.0
smoothing: 0.3           # weight of the new frame's log-scale (1 = no filter)
gate_ratio: 1.5          # a scale jump beyond this factor is an outlier (null: off)
gate_patience: 5
tukey_c: 4.685
iterations: 10
metric_policy: bounded   # a metric model: median (the ToF's scale) | bounded | none
max_correction: 0.1      # bounded: the applied scale stays within 1 +- this
