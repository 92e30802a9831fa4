"""The TensorRT FP16 engine, built from ``model.fp16.onnx`` as a *strongly typed* network.

The FP16 ONNX already fixes every tensor's precision (FP16 compute, the linear attention in
FP32, FP32 inputs and outputs), so TensorRT is told to follow the graph's types instead of
choosing precisions itself: that is how the attention stays pinned to FP32 (TensorRT 10.12+
``STRONGLY_TYPED``; TensorRT 11 builds every network that way). Engines are specific to the
GPU and TensorRT version, so they are normally built on the robot: without the
``tensorrt`` package or a CUDA GPU nothing is built and :func:`trtexec_command` is written
into the bundle's README instead.
"""

from __future__ import annotations

from pathlib import Path

from distill.runtime.tensorrt_runner import EngineRunner

__all__ = ["EngineRunner", "available", "build_engine", "trtexec_command"]


def trtexec_command(onnx_name: str, size: tuple[int, int], max_batch: int = 4) -> str:
    h, w = size
    return (f"trtexec --onnx={onnx_name} --stronglyTyped --saveEngine=model.engine "
            f"--minShapes=image:1x3x{h}x{w} --optShapes=image:1x3x{h}x{w} "
            f"--maxShapes=image:{max_batch}x3x{h}x{w}")


def available() -> tuple[bool, str]:
    """(whether an engine can be built here, why not)."""
    try:
        import tensorrt  # noqa: F401
    except ImportError:
        return False, "the tensorrt package is not installed"
    try:
        import torch

        if not torch.cuda.is_available():
            return False, "no CUDA GPU"
    except ImportError:
        return False, "torch is not installed (needed to check for a GPU)"
    return True, ""


def build_engine(onnx_path: str | Path, engine_path: str | Path, size: tuple[int, int],
                 max_batch: int = 4, workspace_gb: float = 2.0) -> Path:
    """Parse ``onnx_path`` into a strongly typed network and serialise the engine."""
    import tensorrt as trt

    logger = trt.Logger(trt.Logger.WARNING)
    builder = trt.Builder(logger)
    flags = 1 << int(trt.NetworkDefinitionCreationFlag.STRONGLY_TYPED)
    network = builder.create_network(flags)
    parser = trt.OnnxParser(network, logger)
    if not parser.parse(Path(onnx_path).read_bytes()):
        errors = "; ".join(str(parser.get_error(i)) for i in range(parser.num_errors))
        raise RuntimeError(f"{onnx_path}: TensorRT cannot parse it: {errors}")
    config = builder.create_builder_config()
    config.set_memory_pool_limit(trt.MemoryPoolType.WORKSPACE, int(workspace_gb * (1 << 30)))
    h, w = size
    profile = builder.create_optimization_profile()
    name = network.get_input(0).name
    profile.set_shape(name, (1, 3, h, w), (1, 3, h, w), (max_batch, 3, h, w))
    config.add_optimization_profile(profile)
    plan = builder.build_serialized_network(network, config)
    if plan is None:
        raise RuntimeError(f"{onnx_path}: TensorRT failed to build an engine")
    engine_path = Path(engine_path)
    engine_path.write_bytes(bytes(plan))
    return engine_path
