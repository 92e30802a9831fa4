"""Edge-aware smoothness on the predicted depth (paper eq. 4, L_smooth).

Depth gradients are penalised less where the image has an edge, so the student keeps
sharp depth steps at glass, wall and furniture boundaries and is smooth elsewhere
(the Monodepth formulation, applied to mean-normalised depth).
"""

from __future__ import annotations

import torch


def _weighted_mean(d_grad: torch.Tensor, i_grad: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    if d_grad.numel() == 0:          # a one-pixel-wide image has no gradient along that axis
        return like.sum() * 0.0
    return (d_grad.abs() * torch.exp(-i_grad)).mean()


def edge_aware_smoothness(depth: torch.Tensor, image: torch.Tensor,
                          eps: float = 1e-6) -> torch.Tensor:
    """``mean|dx d'| e^{-|dx I|} + mean|dy d'| e^{-|dy I|}`` with ``d' = d / mean(d)``.

    depth: (B, 1, H, W) predicted depth; image: (B, C, H, W) input image (the dataset's
    ImageNet-normalised one is fine: it only rescales each channel's edge strength).
    ``mean(d)`` is taken over each image separately (|mean| clamped to ``eps``, so an
    all-zero prediction gives 0, not NaN), which makes the term independent of the depth
    scale. Image gradients are the mean absolute difference over the channels, x and y
    separately; the means run over all neighbouring pixel pairs of the batch. The whole
    predicted map is regularised, not only pixels with a target.
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"smoothness: depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    if image.dim() != 4 or image.shape[0] != depth.shape[0] or image.shape[2:] != depth.shape[2:]:
        raise ValueError(f"smoothness: image {tuple(image.shape)} does not match depth "
                         f"{tuple(depth.shape)}: expected (B, C, H, W) of the same B, H, W")
    d = depth.float()
    mean = d.mean(dim=(1, 2, 3), keepdim=True)
    d = d / mean.abs().clamp_min(eps)
    img = image.detach().float()
    ix = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(dim=1, keepdim=True)
    iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(dim=1, keepdim=True)
    dx = d[..., :, 1:] - d[..., :, :-1]
    dy = d[..., 1:, :] - d[..., :-1, :]
    return _weighted_mean(dx, ix, d) + _weighted_mean(dy, iy, d)
