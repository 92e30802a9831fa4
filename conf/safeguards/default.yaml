# Safeguards on learned depth (distill/runtime/safeguards.py: SafeguardConfig; keys == fields).
# Used by distill run and distill sim; each is a switch (null / false: off).
floor_margin: null     # r: learned points lower than r x the camera height are dropped (a floor
                       # pixel whose depth is a fraction r short reaches that height)
floor_labels: false    # drop learned pixels the segmentation calls floor
edge_ratio: null       # drop learned pixels whose 3x3 neighbourhood spans more than this depth ratio
persistence: null      # [k, n]: a cell only learned depth marks needs k of its last n updates
clear_margin: null     # learned rays clear only up to (1 - margin) of their length (flicker)
