# distill data synth: render a synthetic frame store.
#   distill data synth scene=glass_corridor frames=459 out=data/synthetic/glass seed=3
defaults:
  - scene: corridor
  - tof: femto_bolt
  - rgb: default
  - teacher_sim: relative_depth
  - _self_

out: ???               # output folder of the frame store
frames: 300            # total frames
sequence_length: 300   # frames per sequence; each sequence is a new scene instance
seed: 0                # every output is a pure function of the config and this seed
fps: 30.0
val_fraction: 0.1      # whole sequences held out when there are several, else the tail
workers: 2             # processes rendering in parallel (0/1: in this process, -1: all cores)
overwrite: false
rgb_format: png        # png | jpg
extra_modalities: []   # also write true surface normals and material ids: [normal, material]
ambient: 0.25          # ambient light level of the RGB renderer
band: [0.05, 2.0]      # height band (m) of the true occupancy map
person_clearance: 0.6  # pedestrians step aside to keep this far (m) from the robot

rig:                   # distill/data/synthetic/rig.py: RigConfig
  width: 320
  height: 240
  hfov_deg: 75.0
  camera_x: 0.10
  camera_height: 0.35
  camera_pitch_deg: 5.0
  lidar_x: 0.12
  lidar_height: 0.20
  lidar_fov_deg: 360.0
  lidar_increment_deg: 0.5
  lidar_range_min: 0.05
  lidar_range_max: 12.0
  lidar_range_noise: 0.01
  lidar_min_signal: 0.004

trajectory:            # distill/data/synthetic/trajectory.py: TrajectoryConfig
  speed: 0.6
  lookahead: 0.6
  sway: 0.08
  sway_period: 7.0
  yaw_jitter: 0.08
  start_fraction: null

hybrid: {}             # HybridConfig overrides used for the target statistics
