# distill ablate: run the ablation graph (recipes/ablation.yaml) phase by phase, resumably.
#   distill ablate scale=smoke                 the whole graph at CI size
#   distill ablate --dry-run                   print the plan (skip / resume / run / rerun)
#   distill ablate --only v7   distill ablate --from v5
#   distill ablate roles.corridor.path=data/corridor roles.general.path=data/nyu
# Every train override (scale=, roles.*, trainer.*, dataset.*) applies to every phase.
defaults:
  - train
  - _self_

graph: ablation      # recipes/<graph>.yaml, or a path to a graph YAML
experiment: ablation # runs/<experiment>/<phase>/ and runs/<experiment>/report.md
only: null           # --only v5,v7: run only these phases (their inputs must be finished)
from_phase: null     # --from v5: start the plan at this phase
dry_run: false       # --dry-run: print the plan and stop
overwrite: false     # replace finished phases trained at another scale (refused otherwise)
