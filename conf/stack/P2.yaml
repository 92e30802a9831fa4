# P2: P1's relative-depth model plus a detector every frame (YOLOv8 there): its boxes label
# the class-aware inflation. semantics.detector=<detector YAML>, or on synthetic scenes the
# simulated detector (distill/data/synthetic/detector.py).
name: P2
depth: relative
detector: true
segmenter: false
