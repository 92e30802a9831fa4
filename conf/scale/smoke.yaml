# @package _global_
# Tiny images and a few steps, for CI and a first look: every recipe keeps its logic
# (backbone, augmentation, data roles, warm starts), only the budgets shrink.
scale:
  name: smoke
  budgets:
    train: {max_epochs: 1, max_steps: 3, batch_size: 4}
    finetune: {max_epochs: 1, max_steps: 3, batch_size: 4}
    pretrain: {max_epochs: 1, max_steps: 3, batch_size: 4}
    route: {max_epochs: 1, max_steps: 3, batch_size: 4}
dataset:
  size: [64, 96]
  loader:
    num_workers: 0
trainer:
  keep_top_k: 1
  image_every_steps: null
synthetic:
  frames: 24
  sequence_length: 24
  size: [64, 96]
  workers: 0
