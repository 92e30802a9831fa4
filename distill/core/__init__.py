"""The paper's equations and shared tables, NumPy only: one home for what training, evaluation
and the robot must agree on (eq. 1 scale fits, eq. 2 validity, the ImageNet normalisation,
the class table). Everything else imports from here; this package imports nothing of
``distill``."""
