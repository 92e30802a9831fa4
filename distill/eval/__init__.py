"""Evaluation: depth and segmentation metrics, reports (``distill eval``)."""
