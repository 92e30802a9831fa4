# Safeguards on learned depth (distill/runtime/safeguards.py: SafeguardConfig; keys == fields).
# Used by distill run and distill sim; each is a switch (null / false: off). The defaults were
# chosen from the truth table (benchmarks/bench_truth.py; docs/runtime.md, "Safeguards").
floor_margin: 0.3      # r: learned points lower than r x the camera height are dropped (a floor
                       # pixel whose depth is a fraction r short reaches that height)
floor_labels: true     # drop learned pixels the segmentation calls floor
edge_ratio: 1.15       # drop learned pixels whose neighbourhood spans more than this depth ratio
edge_window: 5         # the edge test's neighbourhood (3, 5 or 7 pixels of the working grid)
persistence: [3, 5]    # [k, n]: a cell only learned depth marks needs k of its last n updates
tof_edge_ratio: 1.15   # drop ToF pixels whose 3x3 neighbourhood spans more than this ratio (the
                       # ToF's flying pixels) from the obstacle cloud; changes L+S too
glass_contact: true    # glass pixels without a ToF return take the depth of their pane's floor
                       # line (the segmentation's glass; the model's head, else the frame's)
glass_span: 4          # the pane is the vertical plane through the floor-line feet of the columns
                       # this far to either side (0: the plane facing the camera)
glass_keep: true       # cells glass pixels marked stay marked against later rays (up close, depth
                       # looks through a pane and would clear it); a recovery clears them
uncertainty_ratio: 0.2 # drop learned pixels whose expected error (the log_b head of a model
                       # trained with model.uncertainty) exceeds this x their depth; a model
                       # without the head passes unchanged
floor_from_tof: false  # the floor margin measured on the ToF's own floor: floor_tof_k x the 90th
floor_tof_k: 2.0       # percentile of learned depth's error on valid ToF floor pixels, within
floor_margin_min: 0.05 # [floor_margin_min, floor_margin]; held floor_tof_hold_s where the ToF
floor_tof_hold_s: 2.0  # sees no floor (polished), then floor_margin again
