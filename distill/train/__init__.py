"""Training: the student trainer (``distill train``), checkpoints, schedules, distribution."""
