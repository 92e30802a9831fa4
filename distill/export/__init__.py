"""Deployable exports of a trained student (``distill export``): ONNX FP32/FP16/INT8, a
TensorRT FP16 engine where TensorRT exists, parity checks, a manifest and benchmarks."""
