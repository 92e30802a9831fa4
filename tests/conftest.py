"""Shared fixtures: tiny frame stores written with the real writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from distill.data.framestore import Camera, FrameStoreWriter, Lidar, StoreMeta

H, W = 12, 16


def make_meta(modalities=("rgb", "tof", "conf", "gt", "teacher", "seg", "scan"),
              teacher_kind="relative_depth", n_beams=8) -> StoreMeta:
    lidar = Lidar(np.eye(4), -np.pi, -np.pi + 2 * np.pi / n_beams * (n_beams - 1),
                  2 * np.pi / n_beams, 0.05, 10.0)
    return StoreMeta(name="tiny", camera=Camera(W, H, 20.0, 20.0, W / 2, H / 2),
                     lidar=lidar, modalities=tuple(modalities),
                     teacher_kind=teacher_kind if "teacher" in modalities else None,
                     sequences=["seq"], splits={"train": ["seq[0:2]"], "val": ["seq[2:]"]})


def frame_arrays(i: int, n_beams: int = 8) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(i)
    tof = rng.uniform(0.5, 4.0, (H, W)).astype(np.float32)
    tof[0, :] = 0.0
    return {"rgb": rng.integers(0, 256, (H, W, 3), dtype=np.uint8), "tof": tof,
            "conf": rng.uniform(0, 1, (H, W)).astype(np.float32), "gt": tof + 0.01,
            "teacher": (tof * 0.5).astype(np.float32),
            "seg": rng.integers(0, 6, (H, W)).astype(np.uint8),
            "scan": rng.uniform(0.5, 5, n_beams).astype(np.float32)}


@pytest.fixture
def tiny_store(tmp_path):
    """A 4-frame store with every modality; returns its path."""
    root = tmp_path / "store"
    with FrameStoreWriter(root, make_meta()) as w:
        for i in range(4):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    return root


@pytest.fixture
def far_student(tmp_path):
    """An export bundle of a metric "student" that sees everything at 20 m (beyond
    learned_max): a model that is wrong everywhere, for the closed loop."""
    import json

    import torch

    b = tmp_path / "far_student"
    b.mkdir()

    class Far(torch.nn.Module):
        def forward(self, x):
            return x[:, :1] * 0 + 20.0, torch.cat([x[:, :1] * 0] * 6, 1)

    torch.onnx.export(Far(), (torch.zeros(1, 3, 24, 32),), str(b / "model.onnx"),
                      input_names=["image"], output_names=["depth", "seg_logits"],
                      opset_version=17, dynamo=False)
    (b / "manifest.json").write_text(json.dumps({
        "input": {"size": [24, 32], "mean": [0.0] * 3, "std": [1.0] * 3},
        "outputs": {"depth": {"kind": "metric_depth"}}}))
    return b


UPSTREAM_PYTHON = Path(__file__).resolve().parents[1] / ".venv-upstream" / "bin" / "python"


def run_upstream(script: str, out: Path) -> Path:
    """Run ``tests/upstream/<script>`` in the upstream tools' own environment
    (.venv-upstream: ultralytics, segment-anything; ``make upstream``, built by ``make
    test``), writing into ``out``; skipped where that environment is missing."""
    import subprocess

    if not UPSTREAM_PYTHON.is_file():
        pytest.skip("no .venv-upstream (make upstream builds it; make test does)")
    proc = subprocess.run([str(UPSTREAM_PYTHON), str(Path(__file__).parent / "upstream" / script),
                           str(out)], cwd=out, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"tests/upstream/{script} failed:\n{proc.stderr[-3000:]}")
    return out


def tiny_depth_anything(image_size: int):
    """A Depth Anything model of transformers' own classes with random weights (seed 0), a
    few thousand parameters: a 4-layer DINOv2 of width 32, patches of 14."""
    transformers = pytest.importorskip("transformers")
    import torch

    bb = transformers.Dinov2Config(hidden_size=32, num_hidden_layers=4, num_attention_heads=2,
                                   intermediate_size=64, image_size=image_size, patch_size=14,
                                   out_features=["stage1", "stage2", "stage3", "stage4"],
                                   reshape_hidden_states=False)
    cfg = transformers.DepthAnythingConfig(backbone_config=bb, fusion_hidden_size=16,
                                           neck_hidden_sizes=[8, 16, 32, 32], head_hidden_size=8,
                                           reassemble_hidden_size=32, patch_size=14)
    torch.manual_seed(0)
    return transformers.DepthAnythingForDepthEstimation(cfg).eval()
