# The hazard-route specialist (`make specialist ROUTE=hazard_route`, docs/recipes.md): one
# phase trained on a recording of hazard-route layouts (recipes/hazard_route.yaml), evaluated
# on the recording's held-out episodes. Run it with
#   distill ablate graph=specialist_hazard scale=hazard roles.route.path=data/hazard_drive
# (the general phases of recipes/specialist.yaml cost more than the 30 minutes that the
# whole path may take on two cores; docs/recipes.md has what each costs)
phases:
  route: {recipe: hazard_route}

eval_roles: [route]
eval_split: val
teacher: true

report:
  main:
    phase_groups:
      "Hazard-route specialist": [route]
    columns:
      - [Route RMSE, route, rmse]
      - [Route AbsRel, route, abs_rel]
      - [Route delta1, route, delta1]
      - [mIoU (route), route, miou]
  near_range:
    role: route
    band: [0.3, 1.0]
    phases: [route]
