# Training data: frame store(s), hybrid targets and loader (distill.data.dataset.build_dataset).
path: null            # frame store folder (or use mix)
split: train          # split of dataset.yaml used for training; null = all frames
val_split: val        # split the trainer validates on: build_dataset(cfg, split=cfg.val_split)
size: [240, 320]      # training size (H, W): image area/bilinear, every other map nearest
on_error: raise       # raise | skip: a bad frame is replaced by the next good one and counted
seed: 0               # augmentation draws depend only on (seed, epoch, index)
lookback: 8           # earlier frames searched for a good alignment (fallback last_scale;
                      # only frames of the same split are used)
teacher_kind: null    # override dataset.yaml's teacher kind
mix: []               # [{path: ..., weight: 1.0, split: train}, ...] -> MixedDataset
mix_length: null      # items per epoch of the mixture; null = sum of the lengths

hybrid:               # distill.data.hybrid.HybridConfig (paper eq. 1-3)
  tau: 0.5            # ToF confidence threshold (conf == tau is valid)
  d_min: 0.05         # ToF valid range (m), eq. 2
  d_max: 5.0
  d_max_teacher: 10.0 # teacher pixels used up to this depth (beyond the ToF range on purpose)
  gt_d_max: 10.0      # range limit when true depth stands in for ToF (NYU)
  min_valid_fraction: 0.05   # fewer valid ToF pixels than this fraction -> fallback
  fallback: skip_teacher     # skip_teacher | last_scale | global_scale
  global_scale: null         # dataset-level scale for fallback=global_scale
  global_shift: 0.0          # and shift (relative_disparity only)
  eps: 1.0e-3                # eq. 1 excludes teacher values <= eps
  disparity_weighting: confidence   # confidence | uniform (relative_disparity fit)
  glass_contact: false       # glass-aware targets: labelled glass the ToF missed takes its
                             # pane's depth from the floor line, not the teacher's (which
                             # often looks through it); needs labels and T_base_camera
                             # (auto: on where the store has both, else off)

loader:               # distill.data.dataset.LoaderConfig (build_dataset rejects unknown keys)
  batch_size: 16
  num_workers: 2
  pin_memory: false
  drop_last: true          # training always drops the last partial batch (false is refused)
  persistent_workers: true # keep worker processes between epochs (training refuses false)
