"""Export SAM 2 (the sam2 package's model: a config, with a checkpoint or random weights) as
the two ONNX files the runtime's ``OnnxSegmenter`` reads with ``resize: sam2``, in the
signature SAM 2's ONNX exporters share (sam2 ships none of its own):

- ``encoder.onnx``: ``image`` (1, 3, S, S) -> ``high_res_feats_0``, ``high_res_feats_1``,
  ``image_embed``, what ``SAM2ImagePredictor.set_image`` computes after its transforms
  (``forward_image``, ``_prepare_backbone_features``, ``no_mem_embed`` added to the lowest
  level);
- ``decoder.onnx``: ``image_embed``, ``high_res_feats_0``, ``high_res_feats_1``,
  ``point_coords`` (1, K, 2), ``point_labels`` (1, K), ``mask_input`` (1, 1, 4e, 4e),
  ``has_mask_input`` (1,) -> ``masks`` (1, 3, 4e, 4e) low-resolution logits and
  ``iou_predictions`` (1, 3): the prompt encoder and mask decoder as
  ``SAM2ImagePredictor._predict`` runs them, with no ``orig_im_size`` (the runtime resizes
  the logits to the frame, as ``postprocess_masks`` does);
- ``sam2.yaml`` beside them.

Runs where sam2 is installed (``.venv-upstream``; ``make upstream``)::

    .venv-upstream/bin/python benchmarks/export_sam2.py --config sam2.1_hiera_t.yaml \\
        [--checkpoint sam2.1_hiera_tiny.pt] --out runs/sam2_t

Without ``--checkpoint`` the weights are random (seed 0): the model's cost, not its masks.
``tests/upstream/sam2_reference.py`` exports a reduced model with the same wrappers and
checks them against ``SAM2ImagePredictor``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import sam2
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from sam2.modeling.sam2_base import SAM2Base
from segmenter_files import parser, report, write_yaml

CONFIGS = Path(sam2.__file__).parent / "configs"


def config_path(name: str) -> Path:
    """A sam2 config by file name (``sam2.1_hiera_t.yaml``) or path."""
    p = Path(name)
    if p.is_file():
        return p
    found = sorted(CONFIGS.rglob(p.name))
    if not found:
        raise SystemExit(f"--config {name}: not a file, and not among sam2's configs "
                         f"{sorted(q.name for q in CONFIGS.rglob('*.yaml'))}")
    return found[0]


def build(config: Path, checkpoint: Path | None = None, seed: int = 0,
          edit=None) -> SAM2Base:
    """The model of a sam2 config (``edit(cfg.model)`` may change it first), with the
    checkpoint's weights or random ones."""
    torch.manual_seed(seed)
    cfg = OmegaConf.load(config).model
    if edit is not None:
        edit(cfg)
    model = instantiate(cfg, _recursive_=True)
    if checkpoint is not None:
        state = torch.load(checkpoint, map_location="cpu", weights_only=True)["model"]
        missing, unexpected = model.load_state_dict(state)
        if missing or unexpected:
            raise SystemExit(f"{checkpoint}: missing {missing[:5]}, unexpected "
                             f"{unexpected[:5]} for {config.name}")
    return model.eval()


class Encoder(torch.nn.Module):
    """``SAM2ImagePredictor.set_image`` after the transforms: the three feature maps."""

    def __init__(self, model: SAM2Base):
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor):
        m = self.model
        _, feats, _, sizes = m._prepare_backbone_features(m.forward_image(image))
        if m.directly_add_no_mem_embed:
            feats[-1] = feats[-1] + m.no_mem_embed
        maps = [f.permute(1, 2, 0).reshape(1, -1, h, w) for f, (h, w)
                in zip(feats, sizes, strict=True)]
        return maps[0], maps[1], maps[2]


class Decoder(torch.nn.Module):
    """``SAM2ImagePredictor._predict`` for one prompt set: the prompt encoder (the points
    padded as it pads them, the mask prompt or the no-mask embedding) and the mask decoder
    with three masks."""

    def __init__(self, model: SAM2Base):
        super().__init__()
        self.model = model

    def forward(self, image_embed, high_res_feats_0, high_res_feats_1, point_coords,
                point_labels, mask_input, has_mask_input):
        pe = self.model.sam_prompt_encoder
        sparse = pe._embed_points(point_coords, point_labels, pad=True)
        has = has_mask_input.reshape(1, 1, 1, 1)
        no_mask = pe.no_mask_embed.weight.reshape(1, -1, 1, 1).expand(
            1, -1, *pe.image_embedding_size)
        dense = has * pe._embed_masks(mask_input) + (1 - has) * no_mask
        masks, iou, _, _ = self.model.sam_mask_decoder(
            image_embeddings=image_embed, image_pe=pe.get_dense_pe(),
            sparse_prompt_embeddings=sparse, dense_prompt_embeddings=dense,
            multimask_output=True, repeat_image=False,
            high_res_features=[high_res_feats_0, high_res_feats_1])
        return masks, iou


def export(model: SAM2Base, out: Path) -> Path:
    """``encoder.onnx``, ``decoder.onnx`` and ``sam2.yaml`` into ``out``; the YAML's path."""
    out.mkdir(parents=True, exist_ok=True)
    warnings.filterwarnings("ignore")
    size = model.image_size
    with torch.no_grad():
        image = torch.zeros(1, 3, size, size)
        torch.onnx.export(Encoder(model), (image,), str(out / "encoder.onnx"),
                          input_names=["image"],
                          output_names=["high_res_feats_0", "high_res_feats_1",
                                        "image_embed"], opset_version=17, dynamo=False)
        f0, f1, emb = Encoder(model)(image)
        dummy = {"image_embed": emb, "high_res_feats_0": f0, "high_res_feats_1": f1,
                 "point_coords": torch.randint(0, size, (1, 2, 2), dtype=torch.float),
                 "point_labels": torch.tensor([[2.0, 3.0]]),
                 "mask_input": torch.zeros(1, 1, 4 * emb.shape[-2], 4 * emb.shape[-1]),
                 "has_mask_input": torch.zeros(1)}
        torch.onnx.export(Decoder(model), tuple(dummy.values()), str(out / "decoder.onnx"),
                          input_names=list(dummy), output_names=["masks", "iou_predictions"],
                          opset_version=17, dynamic_axes={"point_coords": {1: "num_points"},
                                                          "point_labels": {1: "num_points"}},
                          dynamo=False)
    return write_yaml(out, "sam2", size, "sam2")


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__, "--config", "a sam2 .pt", default="sam2.1_hiera_t.yaml",
                  help="a sam2 config, by name or path (default: %(default)s)").parse_args(argv)
    model = build(config_path(args.config), args.checkpoint)
    report(export(model, args.out), args.config, model, args.checkpoint)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
