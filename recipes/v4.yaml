# @package _global_
# V4: V3 with the EfficientViT-B1 backbone.
defaults:
  - v3
  - override /model: efficientvit_b1

phase: v4
summary: + EfficientViT-B1 backbone
