# @package _global_
# V6, stage 1: V5 trained on the broad indoor set (SUN RGB-D / DIODE in the paper; the
# pretrain role). Stage 2 (v6.yaml) continues on the general set from this checkpoint.
defaults:
  - v5

phase: v6_pretrain
summary: V6 stage 1, pretraining on the broad indoor set
train_roles: [pretrain]
budget: pretrain
