# @package _global_
# The hazard-route specialist's one phase (recipes/specialist_hazard.yaml): EfficientViT-B1
# (V4's student, without augmentation) trained from scratch on a recording of hazard-route
# layouts alone, with glass-aware targets: labelled glass the ToF missed takes its pane's
# floor-line depth instead of the teacher's, which looks through half the panes.
defaults:
  - v4

phase: route
summary: hazard-route specialist (route recording only, glass-aware targets)
train_roles: [route]
budget: route
dataset:
  hybrid:
    glass_contact: true
