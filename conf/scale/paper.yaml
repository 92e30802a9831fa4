# @package _global_
# The paper's budgets (section "Compact Student Training Objective"): 240x320 input,
# 200 epochs at batch 16 on the general set, 50 epochs at batch 128 for corridor
# fine-tuning. The pretraining budget is not given in the paper: 50 epochs at batch 16.
scale:
  name: paper
  budgets:                 # a recipe picks one with budget=...
    train: {max_epochs: 200, max_steps: null, batch_size: 16}
    finetune: {max_epochs: 50, max_steps: null, batch_size: 128}
    pretrain: {max_epochs: 50, max_steps: null, batch_size: 16}
    route: {max_epochs: 50, max_steps: null, batch_size: 128}   # V9 on a route: V9's budget
dataset:
  size: [240, 320]
synthetic:                 # synthetic role stores (distill/data/roles.py), per scene
  frames: 1500
  sequence_length: 300
  size: [240, 320]
  workers: 2
