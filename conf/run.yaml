# distill run: replay recorded or synthetic frames through the fusion runtime, one row per
# configuration.
#   distill run store=data/glass configs=[L,L+S,L+D] backend.kind=labels
#   distill run store=data/corridor backend.kind=onnx backend.path=export/v9 bag=true
#   distill run synthetic.scenes=[corridor,lobby]        (the world live, side by side)
store: null           # a frame store (synthetic stores carry truth: map.yaml, dynamic.csv)
synthetic:            # or the synthetic world rendered live (when store is null)
  scenes: []
  frames: 90
  seed: 0
  size: null          # [H, W] camera size; null = conf/synth.yaml's rig
seq: null             # a sequence of the store; null = its first
max_frames: null
configs: [L, L+S, L+D]
reference: L          # IoU / detection / FPR are measured against this configuration
backend:
  kind: labels        # onnx (bundle, model YAML or .onnx) | torch (checkpoint) | labels
                      # (the store's teacher labels, calibrated per frame) | none
  path: null
out: null             # default runs/run/<source>: metrics.json, table.md, overlay PNG/GIF
bag: false            # also write out/replay_bag: an mcap ROS 2 bag with /<config>/fused_depth
                      # (Image 32FC1), /<config>/obstacles (PointCloud2), /<config>/costmap
                      # (OccupancyGrid)
