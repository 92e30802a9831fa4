"""Closed-loop corridor navigation in the synthetic world (``distill sim``)."""
