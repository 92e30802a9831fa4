"""Lightweight transposed-convolution decoder of the student (paper, "Compact Student").

From the stride-32 feature, three stages each upsample by 2 with a transposed convolution
and fuse the backbone's skip feature at strides 16, 8 and 4 (concatenate, then a 3x3 conv),
ending in a stride-4 feature map. The student holds two of these (depth and segmentation)
reading the same backbone features, each followed by its own prediction head.

Every shape step is trace-friendly: the upsampled map is fitted to its skip by a fixed
one-pixel pad and a crop to the skip's size read from the tensor, so one TorchScript trace
or ONNX export serves every input size.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from distill.core.errors import InputError
from distill.models.registry import register_decoder


class ConvNormAct(nn.Sequential):
    """Conv (no bias) -> BatchNorm -> ReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2,
                      bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )


def fit_to(x: Tensor, ref: Tensor) -> Tensor:
    """Crop (or zero-pad by one) ``x`` at the bottom/right to the spatial size of ``ref``.

    A stride-2 transposed conv doubles the size, so it lands within one pixel of the skip:
    one too many where the backbone rounds odd sizes up (padded stride-2 convs, e.g.
    EfficientViT, MobileNetV3), one too few where it rounds down (unpadded patch merging).
    Padding by one then cropping is the same graph for every input size (no Python branch).
    """
    x = F.pad(x, (0, 1, 0, 1))
    return x[:, :, : ref.shape[2], : ref.shape[3]]


class UpFuse(nn.Module):
    """One decoder stage: x2 transposed conv, fit to the skip, concatenate, 3x3 conv."""

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int) -> None:
        super().__init__()
        self.up = nn.Sequential(
            nn.ConvTranspose2d(in_channels, out_channels, kernel_size=2, stride=2, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )
        self.fuse = ConvNormAct(out_channels + skip_channels, out_channels)

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        x = fit_to(self.up(x), skip)
        return self.fuse(torch.cat([x, skip], dim=1))


@register_decoder("transposed_conv")
class TransposedConvDecoder(nn.Module):
    """Three :class:`UpFuse` stages, to strides 16, 8 and 4.

    ``encoder_channels``: backbone widths at strides (4, 8, 16, 32);
    ``decoder_channels``: stage widths at strides (16, 8, 4); the last is ``out_channels``,
    the width of the stride-4 map it returns.
    """

    def __init__(self, encoder_channels: Sequence[int], decoder_channels: Sequence[int]) -> None:
        super().__init__()
        if len(encoder_channels) != 4:
            raise InputError(f"encoder_channels: expected 4 widths (strides 4, 8, 16, 32), "
                             f"got {list(encoder_channels)}")
        if len(decoder_channels) != 3 or any(c < 1 for c in decoder_channels):
            raise InputError(f"decoder_channels: expected 3 positive widths (strides 16, 8, "
                             f"4), got {list(decoder_channels)}")
        c4, c8, c16, c32 = encoder_channels
        d16, d8, d4 = decoder_channels
        self.up16 = UpFuse(c32, c16, d16)
        self.up8 = UpFuse(d16, c8, d8)
        self.up4 = UpFuse(d8, c4, d4)
        self.out_channels = d4

    def forward(self, features: Sequence[Tensor]) -> Tensor:
        f4, f8, f16, f32 = features
        x = self.up16(f32, f16)
        x = self.up8(x, f8)
        return self.up4(x, f4)
