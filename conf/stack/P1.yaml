# P1 (the paper's Table "Perception stack configurations"): a relative-depth model alone
# (DA3-Small there; backend.* here, the simulated teacher by default), calibrated to metric
# scale by the ToF. No semantics: the class-aware configurations are refused.
name: P1
depth: relative   # relative: a relative-depth model | student: the distilled student
detector: false   # a detector every frame (semantics.detector, or the simulated one)
segmenter: false  # a promptable segmenter on events (semantics.segmenter, semantics.trigger)
