# @package _global_
# The deployment-route specialist on 2 CPU cores (recipes/specialist.yaml, `make specialist`):
# the sim rig's 120x160 input (the size the robot runs), short general phases, and most of
# the budget on the route. The whole path, recording and evaluation included, fits in about
# 25 minutes (docs/recipes.md).
scale:
  name: route
  budgets:
    pretrain: {max_epochs: 100, max_steps: 1200, batch_size: 8}
    train: {max_epochs: 100, max_steps: 400, batch_size: 8}
    finetune: {max_epochs: 100, max_steps: 2000, batch_size: 8}
    route: {max_epochs: 100, max_steps: 2000, batch_size: 8}
dataset:
  size: [120, 160]
  loader:
    num_workers: 0   # loader workers gain nothing at this size on 2 cores (benchmarks/bench_train.py)
trainer:
  keep_top_k: 1
  image_every_steps: 500
synthetic:
  frames: 300
  sequence_length: 300
  size: [120, 160]
  workers: 2
