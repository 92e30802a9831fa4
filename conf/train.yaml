# distill train: train a student.
#   distill train data=data/demo/corridor trainer.max_steps=200
#   torchrun --nproc_per_node 2 -m distill train data=... (DDP; batch size is per process)
defaults:
  - model: efficientvit_b1
  - loss: default
  - dataset: default
  - aug: none
  - _self_
  - scale: paper           # budgets and sizes: paper | smoke (conf/scale/)
  - optional recipe: null  # a phase recipe from recipes/: recipe=v5

data: null                 # shortcut for dataset.path: a frame store folder
experiment: default
phase: main
runs_root: runs
run_dir: ${runs_root}/${experiment}/${phase}   # checkpoints/, tb/, config.yaml, metrics.json
seed: 0
resume: auto               # auto: continue from run_dir/checkpoints/last.pt if it exists;
                           # never: start fresh; or a checkpoint path
init_from: null            # weights only (fine-tuning): a checkpoint file or a phase name
summary: null              # what the recipe changes (set by recipes/*.yaml, shown in reports)
budget: train              # the scale's budget used: train | finetune | pretrain | route

# named data roles (distill/data/roles.py); a recipe trains on train_roles when neither
# data= nor dataset.path/mix is given. Point a role at real data with one override:
#   roles.general.path=data/nyu   roles.corridor.path=data/corridor
train_roles: [general]
roles:
  general: {path: null, scenes: [rooms], seed: 100}               # NYU in the paper
  pretrain: {path: null, scenes: [rooms, lobby, corridor], seed: 200}   # SUN RGB-D / DIODE
  corridor: {path: null, scenes: [corridor, glass_corridor], seed: 300} # the Femto Bolt run
  dynamic: {path: null, scenes: [lobby], seed: 400}               # LILocBench dynamics_0
  # the route a robot drives (recipes/v9_route.yaml): point it at a recording of the route
  # (distill sim record=...; a bag through the converters); null renders the scene's
  # synthetic trajectory instead, which never leaves the corridor's centre line
  route: {path: null, scenes: [nav_corridor_pillars], seed: 500}
data_root: data            # synthetic role stores are cached in data_root/synthetic/

dataset:
  loader:
    batch_size: ${scale.budgets.${budget}.batch_size}

trainer:                   # distill/train/trainer.py: TrainerConfig
  max_epochs: ${scale.budgets.${budget}.max_epochs}
  max_steps: ${scale.budgets.${budget}.max_steps}   # overrides max_epochs when set
  lr: 1.0e-3               # decoder lr; the encoder gets lr * encoder_lr_mult
  encoder_lr_mult: 0.1     # for an encoder with weights (see encoder_init); a random one gets x1
  weight_decay: 1.0e-4     # none on norms and biases
  warmup_steps: 0
  min_lr_ratio: 0.0        # cosine annealing per step down to lr * min_lr_ratio
  freeze_encoder_epochs: 5 # epochs with the encoder frozen, for an encoder with weights only
  encoder_init: auto       # auto: weights from model.pretrained or init_from -> pretrained rules
                           # (frozen first, lr x encoder_lr_mult), else random (trained from
                           # step 0 at lr x1); pretrained | random force one
  grad_clip: 1.0
  precision: auto          # auto (bf16 autocast on a CPU with bf16 instructions, else fp32; fp16 + grad scaler on CUDA) | bf16 | fp16 | fp32
  channels_last: true
  compile: false           # torch.compile the model
  threads: null            # torch intra-op threads; null = torch's default (one per core)
  ema: false               # keep an EMA of the weights and validate with it
  ema_decay: 0.999
  device: auto             # auto | cpu | cuda | cuda:N
  val_every_epochs: 1
  val_every_steps: null
  log_every_steps: 10
  image_every_steps: 200   # TensorBoard image grid (RGB, target with source, prediction, seg)
  ckpt_every_steps: null   # last.pt also every N steps (always at the end of every epoch)
  best_metric: val/rmse
  best_mode: min
  keep_top_k: 3
  max_nonfinite_in_row: 10
  progress: true
