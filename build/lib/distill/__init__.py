"""Bootstrap Distill: depth + segmentation students for indoor robots, and their fusion runtime."""

__version__ = "0.1.0"
