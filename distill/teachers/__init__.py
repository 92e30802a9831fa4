"""Depth teachers (ONNX, transformers, simulated) and ``distill label``."""
