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

from sam2.modeling.sam2_base import SAM2Base
from sam2.sam2_image_predictor import SAM2ImagePredictor

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from box_prompt import save_reference, spread_masks  # noqa: E402 (beside this script)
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
    spread_masks(model.sam_mask_decoder)
    return model


def main(out: Path) -> None:
    model = small_sam2()
    save_reference(out, SAM2ImagePredictor(model))
    export(model, out)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
