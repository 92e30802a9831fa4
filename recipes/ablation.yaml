# The paper's distillation ablation (Tables "Student distillation ablation" and "Near-range
# depth accuracy") as a dependency graph for `distill ablate`. Not a recipe: run it with
#   distill ablate scale=smoke          (CI size)      distill ablate --dry-run
#   distill ablate --only v7            distill ablate --from v5
# A phase trains recipes/<recipe>.yaml in runs/<experiment>/<phase>/ after the phases in
# `after` (those it warm-starts from must be listed). `overrides` adds train overrides for
# that phase only. Add a phase: write recipes/<name>.yaml and list it here.
phases:
  v3: {recipe: v3}
  v4: {recipe: v4}
  v5: {recipe: v5}
  v6_pretrain: {recipe: v6_pretrain}
  v6: {recipe: v6, after: [v6_pretrain]}
  v7: {recipe: v7, after: [v5]}
  v8: {recipe: v8, after: [v5]}
  v9: {recipe: v9, after: [v6]}
  # V9 on the deployment route (ours: the specialist that drives the closed loop; point
  # roles.route.path at a recording of the route, docs/recipes.md)
  route: {recipe: v9_route, after: [v6]}

# every finished phase is evaluated on the validation split of each of these roles
eval_roles: [general, pretrain, corridor, dynamic, route]
eval_split: val
teacher: true                  # the teacher's own row in both tables

# the report's two tables (runs/<experiment>/report.md)
report:
  main:                        # Table "Student distillation ablation"
    phase_groups:
      "Phase 1: general-purpose student (cumulative)": [v3, v4, v5, v6]
      "Phase 2: domain adaptation strategies": [v7, v8, v9, route]
    columns:                   # [header, role, metric]
      - [General RMSE, general, rmse]
      - [mIoU, general, miou]
      - [Dynamic RMSE, dynamic, rmse]
      - [Corridor RMSE, corridor, rmse]
      - [Route RMSE, route, rmse]
  near_range:                  # Table "Near-range depth accuracy" on the corridor split
    role: corridor
    band: [0.3, 1.0]
    phases: [v4, v7, v9]
