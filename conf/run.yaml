# distill run: replay recorded or synthetic frames through the fusion runtime, one row per
# configuration.
#   distill run store=data/glass configs=[L,L+S,L+D] backend.kind=labels
#   distill run store=data/corridor backend.kind=onnx backend.path=export/v9 bag=true
#   distill run synthetic.scenes=[corridor,lobby]        (the world live, side by side)
#   distill run rosbag.bag=my_bag rosbag.topics.rgb=/cam/color rosbag.topics.depth=/tof/depth \
#       rosbag.topics.camera_info=/cam/info rosbag.topics.scan=/scan rosbag.topics.odom=/odom \
#       configs=[L,L+S] backend.kind=none               (a ROS bag read directly)
#   distill run configs=[L+D] runtime.costmap.inflation_radius=0.4   (any runtime value)
#   distill run synthetic.scenes=[lobby] stack=P3 configs=[A5]   (the paper's stack P3)
defaults:
  - convert_rosbag@rosbag   # the converter's topic mapping and options, under rosbag.*
  - safeguards: default     # on learned depth (conf/safeguards/): safeguards.persistence=[3,5]
  - calibration: default    # scale calibration (conf/calibration/): calibration.metric_policy=none
  - supervisor: default     # slow down / stop on doubt (conf/supervisor/): supervisor=on
  - /runtime_settings@runtime   # validity, cloud, costmap (distill/runtime/pipeline.py:
                                # RuntimeSettings): runtime.costmap.inflation_radius=0.4
  - stack: none              # a named perception stack (conf/stack/): stack=P1|P2|P3|P4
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
labels: model         # model: the runtime gets labels only from a model (the depth model's
                      # head, a detector): what a robot has | truth: the frames' own labels
                      # (the synthetic world's, a store's), in place of the model's: an
                      # oracle, named so in the table (metrics.json: label_source per config)
semantics:            # labels for the class-aware configurations (A5, A6, L+D+dyn) from a
  kind: none          # detector: none | sim (the synthetic world's simulated detector,
                      # synthetic.scenes only) | onnx (semantics.detector=<detector YAML>)
                      # | truth (the frames' own labels: the bound the others are
                      # measured against)
  refine: false       # true: a segmenter refines the boxes when the trigger fires (P3)
  refine_boxes: event # which boxes an event refines: event (its new tracks and the boxes
                      # without a carried mask; all on a coverage/refresh event) | all
  detector: null      # onnx: the detector YAML (distill/runtime/detector.py)
  segmenter: null     # with refine: the segmenter YAML (distill/runtime/segmenter.py); with
                      # kind=sim it refines the simulated detector's boxes (else the
                      # simulated masks)
  trigger:            # the event rules (distill/runtime/trigger.py: TriggerConfig); null
                      # switches a rule off
    new_track_classes: [person, glass]   # a detection of these that starts a track
    track_iou: 0.3                       # a box continues one of IoU >= this
    track_memory: 5                      # ... of the last n frames
    confirm_frames: 2                    # a new track counts once seen this many frames
    coverage_below: 0.3                  # the valid ToF fraction falls below this
    entropy_above: null                  # (not in a replay: no segmentation entropy)
    refresh_every: null                  # at least every n frames
    min_gap: 1                           # never twice within this many frames
  sim:                # the simulated detector and segmenter (distill/data/synthetic/
                      # detector.py: SimDetectorConfig), the project's assumptions
    classes: [person, furniture, glass]
    p_max: 0.95          # detection probability of a near, fully visible object
    miss_scale_m: 12.0   # misses rise with distance: p_max * exp(-d / scale)
    min_pixels: 150      # ... and occlusion: * min(1, visible pixels / this)
    jitter: 0.05         # box side noise, a fraction of the box size (1 sigma)
    confusion: 0.03      # a found object labelled as another detected class
    false_positives: 0.1 # Poisson mean of spurious boxes per frame
    mask_error_px: 2     # the segmenter's boundary error (grow or shrink, pixels)
    score: 0.8
