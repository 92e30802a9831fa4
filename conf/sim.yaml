# distill sim: closed-loop corridor navigation in the synthetic world (distill/sim/).
#   distill sim                                           # ground truth and the teacher
#   distill sim sources=[gt,student] bundle=export/v9     # the student through ONNX Runtime
#   distill sim seeds=3 scene.length=6 gif=false          # shorter and faster
#   distill sim scene=nav_corridor                        # the paper's empty corridor
#   distill sim config=L+D                                # any named runtime configuration
#   distill sim scene=hazard_route config=[L,L+S,L+D]     # several, one row each, same seeds
#   distill sim scene=hazard_route layouts=[0,1,2] seeds=4   # several layouts of a scene
#   distill sim runtime.costmap.inflation_radius=0.4      # any runtime value (as distill run)
defaults:
  - scene: nav_corridor_pillars   # conf/scene/*.yaml: 12 m long, 1.2 m passable, 3 pillars
  - safeguards: default           # on learned depth (conf/safeguards/): safeguards.floor_margin=0.3
  - calibration: default          # scale calibration (conf/calibration/): calibration.metric_policy=none
  - supervisor: default           # slow down / stop on doubt (conf/supervisor/): supervisor=on
  - /runtime_settings@runtime     # validity, cloud, costmap (distill/runtime/pipeline.py:
                                  # RuntimeSettings), as distill run: runtime.cloud.stride=2
  - _self_

sources: [gt, teacher]      # gt | student | teacher | blind
bundle: null                # export bundle for the student (distill export ...)
config: source              # conf/runtime/<name>.yaml: source (the depth source alone builds
                            # the costmap: no LiDAR, no ToF pixels; as the paper) | L+D | D | ...
                            # or a list, one row each on the same seeds: config=[L,L+S,L+D]
                            # (a configuration without learned depth runs once, whatever the
                            # sources; its file applies over runtime.*; the costmap's inscribed
                            # and footprint radii are robot.radius)
layouts: null               # a scene with layouts (scene=hazard_route): layout seeds to drive,
                            # seeds episodes each (layouts=[0,1,2,3,4]); null: scene.layout_seed
oracle_labels: false        # true: the runtime gets the world's labels (rows named oracle);
                            # false: labels only from the depth model's own head (a student)
seeds: 10                   # episodes per source, seeds seed_offset .. seed_offset + seeds - 1
seed_offset: 0
rig:                        # camera / LiDAR of conf/synth.yaml's rig, overridden here
  width: 160
  height: 120
robot:                      # distill/sim/robot.py: RobotConfig
  radius: 0.2
  v_max: 0.6
  v_min: -0.2
  w_max: 1.5
  a_max: 1.0
  alpha_max: 3.0
mppi:                       # distill/sim/controller.py: MppiConfig
  samples: 256
  horizon: 20
  temperature: 0.5
  noise_v: 0.3
  noise_w: 0.8
  w_obstacle: 4.0
  collision_cost: 1000.0
  unknown_cost: 0.0         # per step in an unseen cell (costmap.track_unknown=true)
  w_path: 1.0
  w_goal: 2.0
  w_terminal: 20.0
  w_reverse: 2.0
planner:                    # distill/sim/planner.py: PlannerConfig, a global plan on the
  kind: navfn               # costmap for MPPI to follow (Nav2's planner server, NavFn's
  period_s: 1.0             # costs), replanned at 1 Hz; kind=none: the scene's centre line
  neutral_cost: 50.0
  cost_factor: 0.8
  allow_unknown: true
  margin: 0.3               # m: the plan's target stays this far inside the costmap window
  spacing: 0.2              # m between the plan's points
episode:                    # distill/sim/episode.py: EpisodeConfig
  dt: 0.1
  timeout_s: 60.0
  goal_tolerance: 0.25
  start: null               # null: the start of the scene's path, heading along it
  goal: null                # null: its end (a closed path: the vertex farthest away)
  pose_noise: [0.1, 0.1, 0.15]
  stuck_window_s: 4.0
  stuck_progress: 0.1
  recovery_s: 1.0
  max_recoveries: 2
  recovery_clears_costmap: true   # Nav2's recovery clears the costmap (a person's trail) first
  robot_height: 0.5
gif: true                   # animate one episode (top view: costmap, footprint, rollouts)
gif_every: 3                # one picture every n control steps
gif_source: null            # which source's episode; null: the first
gif_seed: null              # which seed; null: the first
gif_side_by_side: false     # one panel per row (configuration and source) on that seed, side
                            # by side: config=[L,L+D] shows what each drove into
out: null                   # default runs/sim/<scene>_<config>_<sources>_seeds<a>-<b>: table.md,
                            # sim.json, episode.gif
record: null                # a folder: every episode's frames written as a frame store (a route
                            # recording to fine-tune a specialist on; one sequence per episode)
record_val_fraction: 0.1    # the last episodes held out as the store's val split
record_overwrite: false
