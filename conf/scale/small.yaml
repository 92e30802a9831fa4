# @package _global_
# A CPU-sized ablation that still learns something (about 20 minutes on 2 cores):
# 96x128 input, 300-frame synthetic stores, 8 epochs per phase at batch 8.
scale:
  name: small
  budgets:
    train: {max_epochs: 8, max_steps: null, batch_size: 8}
    finetune: {max_epochs: 8, max_steps: null, batch_size: 8}
    pretrain: {max_epochs: 8, max_steps: null, batch_size: 8}
    route: {max_epochs: 8, max_steps: null, batch_size: 8}
dataset:
  size: [96, 128]
trainer:
  keep_top_k: 1
  image_every_steps: 100
synthetic:
  frames: 300
  sequence_length: 300
  size: [96, 128]
  workers: 2
