"""Running a serialised TensorRT engine on the robot (optional: needs ``tensorrt``, torch for
the CUDA buffers and a GPU). Building engines is the export's job
(``distill.export.tensorrt_engine``); the runtime's TensorRT backend and the export's parity
check both run them through :class:`EngineRunner`."""

from __future__ import annotations

from pathlib import Path


class EngineRunner:
    """Runs a serialised engine with torch CUDA buffers; ``run(names, feeds)`` has the
    ONNX Runtime session's signature so the parity check and benchmarks use either."""

    def __init__(self, engine_path: str | Path):
        import tensorrt as trt
        import torch

        self.torch = torch
        runtime = trt.Runtime(trt.Logger(trt.Logger.WARNING))
        self.engine = runtime.deserialize_cuda_engine(Path(engine_path).read_bytes())
        if self.engine is None:
            raise RuntimeError(f"{engine_path}: TensorRT cannot load this engine (built for "
                               f"another GPU or TensorRT version?)")
        self.context = self.engine.create_execution_context()
        self.names = [self.engine.get_tensor_name(i) for i in range(self.engine.num_io_tensors)]
        self.trt = trt

    def run(self, names: list[str], feeds: dict):
        torch, trt = self.torch, self.trt
        stream = torch.cuda.current_stream()
        outputs = {}
        for name in self.names:
            if self.engine.get_tensor_mode(name) == trt.TensorIOMode.INPUT:
                x = torch.from_numpy(feeds[name]).cuda().contiguous()
                self.context.set_input_shape(name, tuple(x.shape))
                self.context.set_tensor_address(name, x.data_ptr())
                outputs.setdefault("_inputs", []).append(x)
        for name in self.names:
            if self.engine.get_tensor_mode(name) == trt.TensorIOMode.OUTPUT:
                shape = tuple(self.context.get_tensor_shape(name))
                dtype = {trt.float32: torch.float32, trt.float16: torch.float16}[
                    self.engine.get_tensor_dtype(name)]
                y = torch.empty(shape, dtype=dtype, device="cuda")
                self.context.set_tensor_address(name, y.data_ptr())
                outputs[name] = y
        self.context.execute_async_v3(stream.cuda_stream)
        stream.synchronize()
        return [outputs[n].float().cpu().numpy() for n in names]
