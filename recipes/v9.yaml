# @package _global_
# V9: corridor fine-tuning from V6's checkpoint (the paper's corridor specialist).
defaults:
  - v5

phase: v9
summary: Corridor FT from V6
init_from: v6
train_roles: [corridor]
budget: finetune
