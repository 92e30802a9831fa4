# @package _global_
# V8: mixed general + corridor training from V5's checkpoint (each role half the samples).
# The paper gives no budget for it; it starts from V5 like V7, so it uses finetune.
defaults:
  - v5

phase: v8
summary: Mixed general+corridor from V5
init_from: v5
train_roles: [general, corridor]
budget: finetune
