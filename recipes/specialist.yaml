# The deployment-route specialist: the paper's V9 path (general phases, then fine-tuning on
# the corridor) applied to the route a robot drives. Not a recipe: run it with
#   distill ablate graph=specialist scale=route roles.route.path=data/route_drive
# (`make specialist` records the route first and evaluates the result in the closed loop).
phases:
  v6_pretrain: {recipe: v6_pretrain}
  v6: {recipe: v6, after: [v6_pretrain]}
  route: {recipe: v9_route, after: [v6]}

eval_roles: [route, general]
eval_split: val
teacher: true

report:
  main:
    phase_groups:
      "General phases": [v6_pretrain, v6]
      "Route specialist": [route]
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
