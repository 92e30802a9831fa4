"""Run in the upstream environment (.venv-upstream): a reduced SAM 2 built from the sam2
package's own SAM 2.1 Hiera-T config (random weights; a narrow Hiera of five blocks, a
64-channel neck, one memory-attention layer; SAM 2's own prompt encoder and mask decoder at
1024 pixels), exported by ``benchmarks/export_sam2.py``'s wrappers in the signature SAM 2's
ONNX exporters share, and the masks sam2's own ``SAM2ImagePredictor`` gives for a box on
one frame.

    python tests/upstream/sam2_reference.py OUT

OUT gets ``encoder.onnx``, ``decoder.onnx``, ``sam2.yaml``, ``frame.npy`` (RGB, 96 x 128),
``box.npy``, ``reference.npy`` (the predictor's mask with the best predicted IoU, bool) and
``scores.npy`` (its three predicted IoUs). No network.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
from sam2.modeling.sam2_base import SAM2Base
from sam2.sam2_image_predictor import SAM2ImagePredictor

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from export_sam2 import build, config_path, export  # noqa: E402

DIM, TRUNK = 64, 16   # the neck's (and so the decoder's) channels; Hiera's first stage's


def small_sam2(seed: int = 7) -> SAM2Base:
    """Seed 7: the box's best mask leads the next by 0.05 in predicted IoU, so float
    differences between the predictor and the exports cannot change which one is best."""

    def shrink(cfg):
        trunk = cfg.image_encoder.trunk
        trunk.embed_dim, trunk.stages, trunk.global_att_blocks = TRUNK, [1, 1, 2, 1], [3]
        neck = cfg.image_encoder.neck
        neck.d_model = DIM
        neck.position_encoding.num_pos_feats = DIM
        neck.backbone_channel_list = [TRUNK * 8, TRUNK * 4, TRUNK * 2, TRUNK]
        cfg.memory_attention.num_layers = 1

    model = build(config_path("sam2.1_hiera_t.yaml"), seed=seed, edit=shrink)
    with torch.no_grad():   # zero-mean mask weights, so a mask is not the whole frame
        for mlp in model.sam_mask_decoder.output_hypernetworks_mlps:
            torch.nn.init.normal_(mlp.layers[-1].weight, 0.0, 1.0)
            torch.nn.init.zeros_(mlp.layers[-1].bias)
    return model


def frame() -> np.ndarray:
    """A dark room with a bright box in it, and noise, 96 x 128 (4:3 like a camera)."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(20, 60, (96, 128, 3)).astype(np.uint8)
    rgb[30:80, 40:100] = rng.integers(180, 240, (50, 60, 3))
    return rgb


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    model = small_sam2()
    rgb, box = frame(), np.array([36, 26, 104, 84], np.float32)
    np.save(out / "frame.npy", rgb)
    np.save(out / "box.npy", box)
    pred = SAM2ImagePredictor(model)
    pred.set_image(rgb)
    masks, scores, _ = pred.predict(box=box, multimask_output=True)
    np.save(out / "reference.npy", masks[int(np.argmax(scores))] > 0)
    np.save(out / "scores.npy", scores)
    export(model, out)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
