# @package _global_
# V5: V4 with deployment augmentation (rotation +-10 deg, scale jitter 0.85-1.15, blur,
# JPEG artefacts, cutout: conf/aug/deploy.yaml).
defaults:
  - v4
  - override /aug: deploy

phase: v5
summary: + deployment augmentation
