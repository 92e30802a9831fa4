# @package _global_
# The hazard-route specialist on 2 CPU cores (recipes/specialist_hazard.yaml, `make specialist
# ROUTE=hazard_route`): the sim rig's 120x160 input and one phase of 1,000 steps at batch 8
# on the route recording (docs/recipes.md has what it costs on the 2-core machine).
scale:
  name: hazard
  eval_max_frames: 300     # the route's val split, first 300 frames per role
  budgets:
    pretrain: {max_epochs: 100, max_steps: 300, batch_size: 8}
    train: {max_epochs: 100, max_steps: 300, batch_size: 8}
    finetune: {max_epochs: 100, max_steps: 300, batch_size: 8}
    route: {max_epochs: 100, max_steps: 1000, batch_size: 8}
dataset:
  size: [120, 160]
  loader:
    num_workers: 0
trainer:
  precision: fp32          # as auto picks on a CPU without bf16 instructions, where bf16
                           # autocast is emulated (docs/training.md); fixed, for the same
                           # run everywhere
  keep_top_k: 1
  image_every_steps: 500
synthetic:
  frames: 300
  sequence_length: 300
  size: [120, 160]
  workers: 2
