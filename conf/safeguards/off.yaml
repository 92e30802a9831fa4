# Every safeguard off: learned depth enters the costmap as the paper's pipeline has it
# (distill run safeguards=off; distill sim safeguards=off).
floor_margin: null
floor_labels: false
edge_ratio: null
edge_window: 5
persistence: null
tof_edge_ratio: null
glass_contact: false
glass_span: 4
glass_keep: false
uncertainty_ratio: null
floor_from_tof: false
floor_tof_k: 2.0
floor_margin_min: 0.05
floor_tof_hold_s: 2.0
