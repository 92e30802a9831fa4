"""Export SAM (segment-anything's model: a registry type, with a checkpoint or random
weights) as the two ONNX files the runtime's ``OnnxSegmenter`` reads with ``resize:
longest_side``:

- ``encoder.onnx``: ``image`` (1, 3, S, S), resized by the long side and padded ->
  ``image_embeddings``, segment-anything's ``image_encoder``;
- ``decoder.onnx``: as segment-anything's ``scripts/export_onnx_model.py`` writes it
  (``SamOnnxModel``, one mask, ``orig_im_size``), with ``image_embeddings``,
  ``point_coords``, ``point_labels``, ``mask_input``, ``has_mask_input`` and ``orig_im_size``
  in, ``masks``, ``iou_predictions`` and ``low_res_masks`` out;
- ``sam.yaml`` beside them.

Runs where segment-anything is installed (``.venv-upstream``; ``make upstream``)::

    .venv-upstream/bin/python benchmarks/export_sam.py --model vit_b \\
        [--checkpoint sam_vit_b_01ec64.pth] --out runs/sam_vit_b

Without ``--checkpoint`` the weights are random (seed 0): the model's cost, not its masks.
``tests/upstream/sam_reference.py`` exports a reduced model the same way and checks it
against ``SamPredictor``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch
from segment_anything import sam_model_registry
from segment_anything.modeling import Sam
from segment_anything.utils.onnx import SamOnnxModel
from segmenter_files import parser, report, write_yaml


def export(sam: Sam, out: Path) -> Path:
    """``encoder.onnx``, ``decoder.onnx`` and ``sam.yaml`` into ``out``; the YAML's path."""
    out.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore")
    size = sam.image_encoder.img_size
    eh, ew = sam.prompt_encoder.image_embedding_size
    with torch.no_grad():
        torch.onnx.export(sam.image_encoder, (torch.zeros(1, 3, size, size),),
                          str(out / "encoder.onnx"), input_names=["image"],
                          output_names=["image_embeddings"], opset_version=17, dynamo=False)
        dummy = {"image_embeddings": torch.randn(1, sam.prompt_encoder.embed_dim, eh, ew),
                 "point_coords": torch.randint(0, size, (1, 5, 2), dtype=torch.float),
                 "point_labels": torch.randint(0, 4, (1, 5), dtype=torch.float),
                 "mask_input": torch.randn(1, 1, 4 * eh, 4 * ew),
                 "has_mask_input": torch.tensor([1], dtype=torch.float),
                 "orig_im_size": torch.tensor([480, 640], dtype=torch.float)}
        torch.onnx.export(SamOnnxModel(sam, return_single_mask=True), tuple(dummy.values()),
                          str(out / "decoder.onnx"), input_names=list(dummy),
                          output_names=["masks", "iou_predictions", "low_res_masks"],
                          opset_version=17, do_constant_folding=True,
                          dynamic_axes={"point_coords": {1: "num_points"},
                                        "point_labels": {1: "num_points"}}, dynamo=False)
    return write_yaml(out, "sam", size, "longest_side")


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__, "--model", "a segment-anything .pth", default="vit_b",
                  choices=sorted(sam_model_registry),
                  help="segment-anything's model type (default: %(default)s)").parse_args(argv)
    torch.manual_seed(0)
    sam = sam_model_registry[args.model](
        checkpoint=str(args.checkpoint) if args.checkpoint else None).eval()
    report(export(sam, args.out), f"SAM {args.model}", sam, args.checkpoint)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
