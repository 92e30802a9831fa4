# @package _global_
# V6: V5 pretrained on the broad indoor set (stage v6_pretrain), then trained on the
# general set from that checkpoint.
defaults:
  - v5

phase: v6
summary: + SUN/DIODE pretraining
init_from: v6_pretrain
train_roles: [general]
