"""Run in the upstream environment (.venv-upstream): a reduced SAM built from
segment-anything's own modules with random weights (a 256-pixel ViT encoder of one block, a
small prompt decoder), exported by ``benchmarks/export_sam.py``: its encoder as ``image`` ->
``image_embeddings`` and its decoder as segment-anything's ``scripts/export_onnx_model.py``
exports it (``SamOnnxModel`` with ``orig_im_size``), and the masks segment-anything's own
``SamPredictor`` gives for a box on one frame.

    python tests/upstream/sam_reference.py OUT

OUT gets ``encoder.onnx``, ``decoder.onnx``, ``sam.yaml``, ``frame.npy`` (RGB, 96 x 128),
``box.npy`` and ``reference.npy`` (the predictor's mask with the best predicted IoU, bool).
No network.
"""

from __future__ import annotations

import sys
from functools import partial
from pathlib import Path

import torch
from segment_anything.modeling import (
    ImageEncoderViT,
    MaskDecoder,
    PromptEncoder,
    Sam,
    TwoWayTransformer,
)
from segment_anything.predictor import SamPredictor

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from box_prompt import save_reference, spread_masks  # noqa: E402 (beside this script)
from export_sam import export  # noqa: E402

IMG, PATCH, DIM = 256, 16, 32


def small_sam() -> Sam:
    torch.manual_seed(0)
    emb = IMG // PATCH
    sam = Sam(
        image_encoder=ImageEncoderViT(
            depth=1, embed_dim=64, img_size=IMG, mlp_ratio=2,
            norm_layer=partial(torch.nn.LayerNorm, eps=1e-6), num_heads=2,
            patch_size=PATCH, qkv_bias=True, use_rel_pos=True, global_attn_indexes=[0],
            window_size=4, out_chans=DIM),
        prompt_encoder=PromptEncoder(embed_dim=DIM, image_embedding_size=(emb, emb),
                                     input_image_size=(IMG, IMG), mask_in_chans=4),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(depth=1, embedding_dim=DIM, mlp_dim=64,
                                          num_heads=2),
            transformer_dim=DIM, iou_head_depth=2, iou_head_hidden_dim=32),
        pixel_mean=[123.675, 116.28, 103.53], pixel_std=[58.395, 57.12, 57.375])
    spread_masks(sam.mask_decoder)
    return sam.eval()


def main(out: Path) -> None:
    sam = small_sam()
    save_reference(out, SamPredictor(sam))
    export(sam, out)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
