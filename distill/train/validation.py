"""The trainer's validation: depth metrics and mIoU summed over ranks, and the picture of a
batch (RGB, target, prediction, segmentation) for TensorBoard."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from distill.core.metrics import DepthMetrics, SegMetrics
from distill.data.distributed import DistInfo, all_reduce_sum
from distill.train.precision import to_device


@torch.no_grad()
def validate(model: torch.nn.Module, loader: DataLoader, device: torch.device,
             dtype: torch.dtype | None, info: DistInfo, channels_last: bool,
             sample: list | None = None) -> dict[str, Any]:
    """Depth metrics against truth (or the hybrid target where a store has no truth) and
    mIoU, summed over ranks. ``sample``, a list, receives the first (batch, outputs)."""
    was_training = model.training
    model.eval()
    depth, seg = DepthMetrics(), SegMetrics()
    for batch in loader:
        b = to_device(batch, device, channels_last)
        with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
            out = model(b["image"])
        if sample is not None and not sample:
            sample.append((batch, out))
        pred = out.depth.float()
        has_gt = b["has_gt"].view(-1, 1, 1, 1).bool()
        ref = torch.where(has_gt, b["gt"], b["target"] * b["target_mask"])
        depth.update(pred, ref)
        seg.update(out.seg_logits.float(), b["seg"])
    depth.load_state(all_reduce_sum(depth.state(), info))
    seg.load_state(all_reduce_sum(seg.state(), info))
    model.train(was_training)
    d, s = depth.compute(), seg.compute()
    out = {f"val/{k}": v for k, v in d.items()}
    out["val/miou"] = s["miou"]
    out.update({f"val/iou/{k}": v for k, v in s["iou"].items()})
    return out


def image_grid(batch: dict[str, Any], out, n: int = 4) -> np.ndarray:
    """(3, H, 4W * rows) uint8: RGB | target (ToF blue-ish, teacher by colour map) | prediction
    | segmentation, for the first ``n`` images."""
    from distill.data.colorize import colorize_depth, colorize_labels, colorize_source
    from distill.data.dataset import denormalize_image

    rows = []
    for i in range(min(n, batch["image"].shape[0])):
        rgb = denormalize_image(batch["image"][i])
        tgt = colorize_depth(batch["target"][i, 0].cpu().numpy())
        src = colorize_source(batch["source"][i, 0].cpu().numpy())
        target = (0.7 * tgt + 0.3 * src).astype(np.uint8)
        pred = colorize_depth(out.depth[i, 0].detach().float().cpu().numpy())
        seg = colorize_labels(out.seg_logits[i].argmax(0).cpu().numpy().astype(np.uint8))
        rows.append(np.concatenate([rgb, target, pred, seg], 1))
    return np.concatenate(rows, 0).transpose(2, 0, 1)
