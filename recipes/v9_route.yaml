# @package _global_
# V9 on a deployment route: the paper's corridor specialist (corridor fine-tuning from V6)
# applied to the route the robot drives, fine-tuned on frames of that route: the `route`
# role, a recording of it (in our world `distill sim record=...`, which drives the route with
# ground-truth depth; on a robot a bag of the route through the converters). Run it with its
# general phases: distill ablate graph=specialist (recipes/specialist.yaml).
defaults:
  - v5

phase: route
summary: Route FT from V6 (the deployment-route specialist)
init_from: v6
train_roles: [route]
budget: route        # its own budget in every scale (conf/scale/): the paper scale gives V9's
trainer:
  # the whole student is warm (init_from: encoder and decoders): there are no new decoders
  # to settle, and at CPU budgets the paper's 5 epochs would be the whole fine-tuning
  freeze_encoder_epochs: 0
  # the route is a new domain for a general encoder trained for minutes: the whole student
  # adapts at the full lr (scale=route, 10 fresh seeds, config=source: 8/10 at the paper's
  # x0.1, 10/10 at x1; docs/recipes.md)
  encoder_lr_mult: 1.0
dataset:
  hybrid:
    # glass-aware targets where the recording has labels (a user's own bag without them
    # trains on the plain hybrid targets): on the hazard route, plain targets let the
    # specialist hit glass in 8 of 50 episodes, glass-aware ones in none (at the
    # route's earlier fixed 1.60 m width; docs/recipes.md)
    glass_contact: auto
