# @package _global_
# V7: corridor fine-tuning from V5's checkpoint (50 epochs at batch 128 in the paper:
# the scale's finetune budget).
defaults:
  - v5

phase: v7
summary: Corridor FT from V5
init_from: v5
train_roles: [corridor]
budget: finetune
