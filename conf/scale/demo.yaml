# @package _global_
# The `make demo` scale: the whole ablation in a few CPU minutes (96x128 input, 150-frame
# synthetic stores, 50 steps per phase at batch 8, the route specialist 300), so that
# `make demo` stays under 10 minutes from a fresh clone on 2 cores (docs/recipes.md has what
# each step costs). Far from the paper's numbers; `small` learns more, `paper` is the
# paper's budget, and `make specialist ROUTE=hazard_route` trains the full hazard specialist.
scale:
  name: demo
  eval_max_frames: 30      # every phase is evaluated on the first 30 frames of each role's val split
  budgets:
    train: {max_epochs: 100, max_steps: 50, batch_size: 8}
    finetune: {max_epochs: 100, max_steps: 50, batch_size: 8}
    pretrain: {max_epochs: 100, max_steps: 50, batch_size: 8}
    route: {max_epochs: 100, max_steps: 300, batch_size: 8}     # the route specialist
dataset:
  size: [96, 128]
  loader:
    num_workers: 0
trainer:
  keep_top_k: 1
  image_every_steps: null
synthetic:
  frames: 150
  sequence_length: 150
  size: [96, 128]
  workers: 2
