# The safety supervisor (distill/runtime/supervisor.py: SupervisorConfig; keys == fields): when
# the runtime doubts its learned depth (learned depth contradicting the ToF's own returns, the
# uncertainty head, a lost scale) the robot slows down, then stops. Off by default;
# supervisor=on (conf/supervisor/on.yaml) or supervisor.enabled=true.
enabled: false
tolerance: 0.15          # a learned pixel off the ToF by more than this (relative) disagrees
disagreement_stop: 0.5   # this share of disagreeing ToF pixels is full doubt
uncertain_stop: 0.5      # this share of learned pixels flagged by the uncertainty head too
min_pixels: 50           # fewer valid ToF pixels to compare: no disagreement measured
slow_at: 0.5             # the speed limit falls from 1 at this doubt to 0 at full doubt
window: 5                # frames the doubt is averaged over
