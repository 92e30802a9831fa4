"""Stand-in networks for the paper's P1-P3 models, for timing only.

No weights can be downloaded here, so ``bench_stacks.py`` times networks built locally
with random weights and the shapes of the paper's models:

- **depth** (DA3-Small): a ViT-S/14 (timm's DINOv2-small architecture, 22 M parameters)
  at 504 x 504 with a light DPT-style head (four token maps fused, upsampled to the input)
  giving relative disparity, exported with the foreign-model YAML of
  :mod:`distill.runtime.backend`;
- **detector** (YOLOv8n): a 3-level convolutional detector at 640 x 640 with the YOLOv8
  output layout (1, 4 + 80, 8400) and YOLO's prior bias (class logits start at p = 0.01),
  so random weights detect almost nothing and NMS costs what it costs on a quiet scene;
- **segmenter** (a SAM-class promptable segmenter): an EfficientViT-B1 image encoder at
  512 x 512 (the EfficientViT-SAM recipe) with a 256-channel 64 x 64 embedding, and a
  prompt decoder with segment-anything's ONNX signature (two cross-attention layers between
  the box's tokens and the embedding, masks at 256 x 256).

Their outputs are meaningless; only their cost is used. The boxes and masks that drive the
trigger and the labels come from the simulated detector (distill/data/synthetic/detector.py)
when the stand-ins are used. Built once into ``root`` (a few seconds each) and reused.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import yaml
from torch import nn
from torch.nn import functional as F

DEPTH_SIZE = (504, 504)
DETECTOR_SIZE = (640, 640)
SEGMENTER_SIZE = (512, 512)
COCO = 80


class DepthStandIn(nn.Module):
    """ViT-S/14 + a DPT-style head -> (1, 1, H, W) relative disparity."""

    def __init__(self, size: tuple[int, int] = DEPTH_SIZE):
        super().__init__()
        import timm

        self.vit = timm.create_model("vit_small_patch14_dinov2", pretrained=False,
                                     img_size=size, num_classes=0)
        self.grid = (size[0] // 14, size[1] // 14)
        self.taps = (2, 5, 8, 11)
        self.proj = nn.ModuleList(nn.Conv2d(384, 64, 1) for _ in self.taps)
        self.fuse = nn.Sequential(nn.Conv2d(256, 64, 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(64, 32, 3, padding=1), nn.ReLU())
        self.out = nn.Conv2d(32, 1, 3, padding=1)
        self.size = size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        v = self.vit
        t = v.norm_pre(v._pos_embed(v.patch_embed(x)))
        maps = []
        for i, blk in enumerate(v.blocks):
            t = blk(t)
            if i in self.taps:
                g = t[:, v.num_prefix_tokens:].transpose(1, 2).reshape(
                    x.shape[0], -1, *self.grid)
                maps.append(self.proj[len(maps)](g))
        y = self.fuse(torch.cat(maps, 1))
        y = F.interpolate(y, scale_factor=4, mode="bilinear", align_corners=False)
        y = F.interpolate(self.out(y), size=self.size, mode="bilinear", align_corners=False)
        return F.softplus(y)


def _cbr(i: int, o: int, s: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(i, o, 3, s, 1, bias=False), nn.BatchNorm2d(o), nn.SiLU())


class DetectorStandIn(nn.Module):
    """Strides 8/16/32 from a small conv backbone -> (1, 4 + C, N), YOLOv8's layout."""

    def __init__(self, classes: int = COCO, size: tuple[int, int] = DETECTOR_SIZE):
        super().__init__()
        w = (16, 32, 64, 128, 256)
        self.stem = nn.Sequential(_cbr(3, w[0], 2), _cbr(w[0], w[1], 2), _cbr(w[1], w[1]))
        self.p3 = nn.Sequential(_cbr(w[1], w[2], 2), _cbr(w[2], w[2]), _cbr(w[2], w[2]))
        self.p4 = nn.Sequential(_cbr(w[2], w[3], 2), _cbr(w[3], w[3]), _cbr(w[3], w[3]))
        self.p5 = nn.Sequential(_cbr(w[3], w[4], 2), _cbr(w[4], w[4]), _cbr(w[4], w[4]))
        self.heads = nn.ModuleList(nn.Sequential(_cbr(c, 64), _cbr(64, 64),
                                                 nn.Conv2d(64, 4 + classes, 1))
                                   for c in w[2:])
        prior = -math.log((1 - 0.01) / 0.01)
        for h in self.heads:
            nn.init.constant_(h[-1].bias[4:], prior)
        self.size = size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f3 = self.p3(self.stem(x))
        f4 = self.p4(f3)
        f5 = self.p5(f4)
        outs = []
        for stride, f, head in zip((8, 16, 32), (f3, f4, f5), self.heads, strict=True):
            y = head(f)
            b, _, h, w = y.shape
            gy, gx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
            cx = (gx.reshape(-1) + 0.5 + torch.tanh(y[:, 0].reshape(b, -1))) * stride
            cy = (gy.reshape(-1) + 0.5 + torch.tanh(y[:, 1].reshape(b, -1))) * stride
            wh = torch.exp(y[:, 2:4].reshape(b, 2, -1).clamp(max=4)) * stride
            cls = torch.sigmoid(y[:, 4:].reshape(b, y.shape[1] - 4, -1))
            outs.append(torch.cat([cx[:, None], cy[:, None], wh, cls], 1))
        return torch.cat(outs, 2)


class EncoderStandIn(nn.Module):
    """EfficientViT-B1 features (strides 8, 16, 32) fused to a (1, 256, 64, 64) embedding."""

    def __init__(self, size: tuple[int, int] = SEGMENTER_SIZE):
        super().__init__()
        import timm

        self.backbone = timm.create_model("efficientvit_b1", pretrained=False,
                                          features_only=True, out_indices=(1, 2, 3))
        chans = self.backbone.feature_info.channels()
        self.lat = nn.ModuleList(nn.Conv2d(c, 256, 1) for c in chans)
        self.neck = nn.Sequential(nn.Conv2d(256, 256, 3, padding=1), nn.GELU(),
                                  nn.Conv2d(256, 256, 1))
        self.side = (size[0] // 8, size[1] // 8)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        feats = self.backbone(image)
        y = sum(F.interpolate(lat(f), size=self.side, mode="bilinear", align_corners=False)
                for lat, f in zip(self.lat, feats, strict=True))
        return self.neck(y)


class DecoderStandIn(nn.Module):
    """segment-anything's ONNX decoder signature: box corner tokens attend to the
    embedding twice, a mask token's dot product with the upscaled embedding gives masks."""

    def __init__(self, dim: int = 256, side: int = 64, size: tuple[int, int] = SEGMENTER_SIZE):
        super().__init__()
        self.point = nn.Linear(2, dim)
        self.label = nn.Embedding(4, dim)
        self.tokens = nn.Parameter(torch.randn(2, dim) * 0.02)   # IoU and mask tokens
        self.pos = nn.Parameter(torch.randn(1, side * side, dim) * 0.02)
        self.mask_in = nn.Conv2d(1, dim, 4, 4)
        self.attn = nn.ModuleList(nn.MultiheadAttention(dim, 8, batch_first=True)
                                  for _ in range(4))
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))
        self.up = nn.Sequential(nn.ConvTranspose2d(dim, 64, 2, 2), nn.GELU(),
                                nn.ConvTranspose2d(64, 32, 2, 2))
        self.hyper = nn.Linear(dim, 32)
        self.iou = nn.Linear(dim, 1)
        self.size = size

    def forward(self, image_embeddings, point_coords, point_labels, mask_input,
                has_mask_input, orig_im_size):
        b, c, h, w = image_embeddings.shape
        p = point_coords / torch.tensor([self.size[1], self.size[0]], dtype=torch.float32)
        tok = self.point(p) + self.label(point_labels.long().clamp(0, 3))
        tok = torch.cat([self.tokens[None].expand(b, -1, -1), tok], 1)
        emb = image_embeddings + has_mask_input.reshape(-1, 1, 1, 1) * self.mask_in(mask_input)
        src = emb.flatten(2).transpose(1, 2) + self.pos
        for i in range(0, 4, 2):
            tok = tok + self.attn[i](tok, src, src, need_weights=False)[0]
            tok = tok + self.mlp(tok)
            src = src + self.attn[i + 1](src, tok, tok, need_weights=False)[0]
        up = self.up(src.transpose(1, 2).reshape(b, c, h, w))
        masks = torch.einsum("bc,bchw->bhw", self.hyper(tok[:, 1]), up)[:, None]
        # SAM upsamples to orig_im_size in the graph; here the runtime resizes the 256 x 256
        # masks itself, and the input is only kept in the signature
        return masks + 0.0 * orig_im_size.sum(), self.iou(tok[:, 0])


def _export(model: nn.Module, args: tuple, path: Path, inputs: list[str],
            outputs: list[str]) -> None:
    import warnings

    model.eval()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the tracer's notes on constants, not problems
        torch.onnx.export(model, args, str(path), input_names=inputs, output_names=outputs,
                          opset_version=17, do_constant_folding=True, dynamo=False)


def build(root: str | Path, depth: tuple[int, int] = DEPTH_SIZE,
          detector: tuple[int, int] = DETECTOR_SIZE,
          segmenter: tuple[int, int] = SEGMENTER_SIZE) -> dict[str, Path]:
    """The three stand-ins and their YAMLs under ``root``, each built (at the given input
    size) when its files are missing and reused otherwise:
    ``{"depth": depth.yaml, "detector": detector.yaml, "segmenter": segmenter.yaml}``."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    out = {"depth": root / "depth.yaml", "detector": root / "detector.yaml",
           "segmenter": root / "segmenter.yaml"}
    if not (out["depth"].is_file() and (root / "depth.onnx").is_file()):
        _export(DepthStandIn(depth), (torch.zeros(1, 3, *depth),), root / "depth.onnx",
                ["image"], ["disparity"])
        out["depth"].write_text(yaml.safe_dump({
            "model": "depth.onnx", "input": {"size": list(depth)},
            "output": {"name": "disparity", "kind": "relative_disparity"}}))
    if not (out["detector"].is_file() and (root / "detector.onnx").is_file()):
        _export(DetectorStandIn(COCO, detector), (torch.zeros(1, 3, *detector),),
                root / "detector.onnx", ["images"], ["output0"])
        names = ["person"] + [f"coco_{i}" for i in range(1, COCO)]
        names[56], names[60] = "chair", "dining table"
        out["detector"].write_text(yaml.safe_dump({
            "model": "detector.onnx", "input": {"size": list(detector), "mean": [0, 0, 0],
                                                 "std": [1, 1, 1]},
            "layout": "yolov8", "classes": names,
            "class_map": {"person": "person", "chair": "furniture",
                          "dining table": "furniture"}}, sort_keys=False))
    if not (out["segmenter"].is_file() and (root / "encoder.onnx").is_file()
            and (root / "decoder.onnx").is_file()):
        _export(EncoderStandIn(segmenter), (torch.zeros(1, 3, *segmenter),),
                root / "encoder.onnx", ["image"], ["image_embeddings"])
        side = segmenter[0] // 8
        _export(DecoderStandIn(side=side, size=segmenter),
                (torch.zeros(1, 256, side, side), torch.zeros(1, 2, 2), torch.zeros(1, 2),
                 torch.zeros(1, 1, 4 * side, 4 * side), torch.zeros(1), torch.zeros(2)),
                root / "decoder.onnx",
                ["image_embeddings", "point_coords", "point_labels", "mask_input",
                 "has_mask_input", "orig_im_size"], ["masks", "iou_predictions"])
        out["segmenter"].write_text(yaml.safe_dump({
            "encoder": "encoder.onnx", "decoder": "decoder.onnx",
            "input": {"size": list(segmenter)}}))
    return out


def parameters(path: str | Path) -> int:
    """The number of weights in an ONNX file's initialisers (for the table)."""
    import numpy as np
    import onnx

    m = onnx.load(str(path), load_external_data=False)
    return int(sum(np.prod(t.dims) for t in m.graph.initializer))
