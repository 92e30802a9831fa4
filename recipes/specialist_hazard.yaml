# The hazard-route specialist (`make specialist ROUTE=hazard_route`, docs/recipes.md): the
# deployment-route specialist's graph (recipes/specialist.yaml) on a recording of hazard-route
# layouts, with glass-aware targets in the route phase: labelled glass that the ToF missed
# takes its pane's floor-line depth instead of the teacher's, which looks through half the
# panes. Run it with
#   distill ablate graph=specialist_hazard scale=route roles.route.path=data/hazard_drive
phases:
  v6_pretrain: {recipe: v6_pretrain}
  v6: {recipe: v6, after: [v6_pretrain]}
  route: {recipe: v9_route, after: [v6], overrides: [dataset.hybrid.glass_contact=true]}

eval_roles: [route, general]
eval_split: val
teacher: true

report:
  main:
    phase_groups:
      "General phases": [v6_pretrain, v6]
      "Hazard-route specialist": [route]
    columns:
      - [Route RMSE, route, rmse]
      - [Route AbsRel, route, abs_rel]
      - [Route delta1, route, delta1]
      - [General RMSE, general, rmse]
      - [mIoU (route), route, miou]
  near_range:
    role: route
    band: [0.3, 1.0]
    phases: [v6, route]
