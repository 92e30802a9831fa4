# distill eval: measure a checkpoint, an export bundle, saved predictions or the teacher.
#   distill eval checkpoint=runs/default/main/checkpoints/best.pt data=data/demo/corridor
#   distill eval bundle=export/v9 data=data/corridor split=val metrics.bands=[[0.3,1.0],[1,3]]
#   distill eval teacher_labels=true data=data/demo/corridor metrics.alignment=median
#   torchrun --nproc_per_node 4 -m distill eval checkpoint=runs/v9/best.pt data=data/nyu device=cuda
#     (each rank evaluates every 4th batch; metrics.json is one process's, exactly)
defaults:
  - dataset: default
  - _self_

checkpoint: null     # a training checkpoint (EMA weights when it has them, see weights)
bundle: null         # an export bundle folder (model.onnx + manifest.json) or an .onnx file
predictions: null    # a folder of <seq>/NNNNNN.npy depth maps in metres (+ .seg.png labels)
teacher_labels: false  # the store's teacher labels, aligned to the ToF per frame
weights: auto        # checkpoint weights: auto (EMA if saved) | model | ema
device: cpu

data: null           # shortcut for dataset.path
split: ${dataset.split}            # split of dataset.yaml; null = every frame
out: null            # default runs/eval/<source>/<data>_<split>: metrics.json, metrics.md, tb/,
                     # worst_frames.png
batch_size: ${dataset.loader.batch_size}   # shortcuts: dataset.loader.* works the same
num_workers: ${dataset.loader.num_workers}
progress: true

dataset:
  split: val         # evaluation reads the validation split by default
  size: null         # checkpoints and bundles run at their own input size; sources without
                     # one (predictions, teacher) at the store's resolution unless set here
  loader:
    batch_size: 8
    num_workers: 0

metrics:             # distill/eval/evaluate.py: EvalConfig
  min_depth: 1.0e-3
  max_depth: 10.0
  alignment: none    # none | median (per image, the paper's DA3 row) | lsq
  truth: auto        # auto: true depth, else valid ToF pixels | gt | tof
  eigen_crop: false  # NYU Eigen crop (scaled to the image size)
  bands: [[0.3, 1.0]]   # range bands [lo, hi) m; the near range is where errors collide
  regions: {}        # pixel subsets within a band, e.g. {floor: [0.3, 2.5], tof_holes: [0.3, 2.5]}:
                     # the true floor, and the ToF holes the runtime fills with learned depth
  worst_k: 4
  max_frames: null
