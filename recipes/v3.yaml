# @package _global_
# V3 (baseline): MobileNetV3-Small student, berHu + cross-entropy with clamped Kendall
# weights, trained on the general set.
defaults:
  - override /model: mobilenetv3_small
  - override /aug: none

phase: v3
summary: MNv3-S, berHu+CE, Kendall (baseline)
train_roles: [general]
