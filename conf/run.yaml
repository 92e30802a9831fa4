# distill run: replay recorded or synthetic frames through the fusion runtime, one row per
# configuration.
#   distill run store=data/glass configs=[L,L+S,L+D] backend.kind=labels
#   distill run store=data/corridor backend.kind=onnx backend.path=export/v9 bag=true
#   distill run synthetic.scenes=[corridor,lobby]        (the world live, side by side)
#   distill run rosbag.bag=my_bag rosbag.topics.rgb=/cam/color rosbag.topics.depth=/tof/depth \
#       rosbag.topics.camera_info=/cam/info rosbag.topics.scan=/scan rosbag.topics.odom=/odom \
#       configs=[L,L+S] backend.kind=none               (a ROS bag read directly)
#   distill run configs=[L+D] runtime.costmap.inflation_radius=0.4   (any runtime value)
defaults:
  - convert_rosbag@rosbag   # the converter's topic mapping and options, under rosbag.*
  - safeguards: default     # on learned depth (conf/safeguards/): safeguards.persistence=[3,5]
  - calibration: default    # scale calibration (conf/calibration/): calibration.metric_policy=none
  - /runtime_settings@runtime   # validity, cloud, costmap (distill/runtime/pipeline.py:
                                # RuntimeSettings): runtime.costmap.inflation_radius=0.4
  - _self_
store: null           # a frame store (synthetic stores carry truth: map.yaml, dynamic.csv)
synthetic:            # or the synthetic world rendered live (when store is null)
  scenes: []
  frames: 90
  start: 0            # the first frame of the trajectory (at fps 30)
  seed: 0
  size: null          # [H, W] camera size; null = conf/synth.yaml's rig
rosbag:               # or a ROS bag read directly (when store is null): the keys of
  bag: null           #   distill data convert-rosbag (topics.*, tf_chain, max_skew_ms,
  out: null           #   T_base_camera, T_base_lidar, ...); out is not used here
seq: null             # a sequence of the store; null = its first
max_frames: null
configs: [L, L+S, L+D]
reference: L          # IoU / detection / FPR are measured against this configuration
backend:
  kind: labels        # onnx (bundle, model YAML or .onnx) | torch (checkpoint) | labels
                      # (the store's teacher labels, calibrated per frame) | none
  path: null
out: null             # default runs/run/<source>: metrics.json, table.md, overlay PNG/GIF
bag: false            # also write out/replay_bag: an mcap ROS 2 bag with /<ns>/fused_depth
                      # (Image 32FC1), /<ns>/obstacles (PointCloud2), /<ns>/costmap
                      # (OccupancyGrid); <ns> = the config in lower case, + as _ (/l_d/costmap)
progress: true        # a bar over the frames (stderr)
semantics:            # labels for the class-aware configurations (A5, A6, L+D+dyn) from a
  kind: none          # detector: none | sim (the synthetic world's simulated detector,
                      # synthetic.scenes only) | onnx (semantics.detector=<detector YAML>)
  refine: false       # true: a segmenter refines the boxes when the trigger fires (P3)
  detector: null      # onnx: the detector YAML (distill/runtime/detector.py)
  segmenter: null     # onnx with refine: the segmenter YAML (distill/runtime/segmenter.py)
  trigger: {}         # TriggerConfig (distill/runtime/trigger.py): trigger.coverage_below=0.2
  sim: {}             # SimDetectorConfig (distill/data/synthetic/detector.py): sim.p_max=0.9
