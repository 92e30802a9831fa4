# distill export: a checkpoint -> a deployable bundle (export/<name>/).
#   distill export checkpoint=runs/ablation/v9/checkpoints/best.pt
#   distill export checkpoint=v9 experiment=ablation benchmark=true    (a phase name)
checkpoint: ???      # a checkpoint file, or a phase of runs_root/experiment
experiment: ablation
runs_root: runs
name: null           # the bundle's name; null = the checkpoint's phase
out: null            # null = export/<name>
overwrite: false
weights: auto        # auto (EMA when saved) | model | ema
size: null           # [H, W]; null = the checkpoint's training size
dynamic_hw: false    # also dynamic height and width
opset: 17
artifacts: [fp32, fp16, int8, engine]   # fp32 is always written (the others derive from it)
max_batch: 4         # TensorRT optimisation profile

data: null           # frame store for parity and calibration frames; null = training data
split: val           # parity frames from this split (when the store has it)
calibration_split: train
parity_frames: 8

int8:                # distill/export/int8.py: Int8Config
  op_types: [Conv]   # [] = every op type ONNX Runtime can quantise
  scopes: []         # only nodes whose name contains one of these (e.g. [decoder]); [] = all
  exclude_depthwise: true
  exclude_attention: true
  per_channel: true
  symmetric_activations: false
  reduce_range: false
  format: qdq
  method: minmax
  calibration_frames: 32

parity:              # an artifact fails when it exceeds any of these against PyTorch FP32
  fp32: {max_abs_m: 1.0e-3, rmse_m: 1.0e-4, seg_agreement: 0.999}
  fp16: {max_abs_m: 0.05, rmse_m: 0.01, seg_agreement: 0.99}
  # 8-bit activations over a 0-10 m output: a few per cent of the depth is expected (a
  # trained EfficientViT-B1 at 96x128: 0.11 m RMSE, 0.5-0.7 m at the worst edge pixel);
  # benchmark=true measures what that costs in accuracy through distill eval
  int8: {max_abs_m: 1.0, rmse_m: 0.2, seg_agreement: 0.95}
  engine: {max_abs_m: 0.05, rmse_m: 0.01, seg_agreement: 0.99}

benchmark: false     # latency, FPS, size, peak memory and accuracy per artifact and backend
bench:
  warmup: 3
  runs: 20
  eval_data: null    # frame store for the accuracy column; null = the parity store
  eval_split: val
  eval_frames: 32
