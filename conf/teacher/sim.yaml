# The synthetic world's simulated teacher on a store's true depth (no glass mistakes):
#   distill label teacher=sim store=data/rooms
type: sim
seed: 0
sim:                     # distill/data/synthetic/teacher.py: TeacherSimConfig overrides
  kind: relative_depth
