# P3: P2 plus a promptable segmenter (SAM2 there) run only when the event trigger fires
# (semantics.trigger): its masks refine the boxes and are carried by them in between.
# semantics.segmenter=<segmenter YAML>, or on synthetic scenes the simulated one.
name: P3
depth: relative
detector: true
segmenter: true
