"""Joint augmentation: nearest maps, identical geometry, image-only photometry, seeding."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from distill.config import ConfigError, compose, to_dataclass
from distill.data.augment import CUTOUT_FILL, AugConfig, JointAugment, resize_sample

H, W = 24, 32
GEOMETRY = AugConfig(hflip_p=1.0, rotate_p=1.0, rotate_deg=10.0, scale_p=1.0,
                     scale_range=(0.85, 1.15))
PHOTO = AugConfig(blur_p=1.0, jpeg_p=1.0, cutout_p=1.0, color_p=1.0)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _sample() -> dict:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 4.0, (1, H, W)).astype(np.float32)
    depth[:, :, :6] = 0.0                                    # an invalid band
    img = np.full((3, H, W), 40, np.uint8)
    img[:, 10:14, 20:24] = 250                               # the image marker
    marker = np.zeros((1, H, W), np.float32)
    marker[:, 10:14, 20:24] = 1.0                            # the same marker as a map
    return {
        "image": torch.from_numpy(img),
        "tof": torch.from_numpy(depth),
        "target_mask": torch.from_numpy(depth > 0),
        "source": torch.from_numpy((depth > 0).astype(np.uint8)),
        "seg": torch.from_numpy(rng.integers(0, 6, (H, W)).astype(np.uint8)),
        "marker": torch.from_numpy(marker),
        # index of every pixel + 1 (0 = brought in from outside)
        "idx": torch.arange(1, H * W + 1, dtype=torch.float32).view(1, H, W),
        "id": "s/000000",
        "scale": 2.0,
    }


ZOOM_OUT = AugConfig(rotate_p=1.0, scale_p=1.0, scale_range=(0.8, 0.8))


@pytest.mark.parametrize("cfg,seed", [(GEOMETRY, 0), (GEOMETRY, 1), (GEOMETRY, 2),
                                      (ZOOM_OUT, 3)])
def test_nearest_keeps_values_and_geometry_is_shared(cfg, seed):
    s = _sample()
    out = JointAugment(cfg)(s, _gen(seed))
    assert not torch.equal(out["idx"], s["idx"])
    # nearest: every output value is an input value or the fill (no blended zeros)
    assert set(out["tof"].unique().tolist()) <= set(s["tof"].unique().tolist()) | {0.0}
    assert set(out["seg"].unique().tolist()) <= set(s["seg"].unique().tolist()) | {255}
    assert out["target_mask"].dtype == torch.bool and out["source"].dtype == torch.uint8
    # every map was resampled at the same source pixels as the index map
    idx = out["idx"].long().view(-1)
    inside = idx > 0
    src = idx[inside] - 1
    for key in ("tof", "target_mask", "source", "marker"):
        assert torch.equal(out[key].reshape(-1)[inside], s[key].reshape(-1)[src]), key
        assert not out[key].reshape(-1)[~inside].any(), key    # fill 0 outside
    assert torch.equal(out["seg"].reshape(-1)[inside], s["seg"].reshape(-1)[src])
    assert torch.all(out["seg"].reshape(-1)[~inside] == 255)
    if cfg is ZOOM_OUT:
        assert (~inside).any()                           # zoom-out brought in outside pixels
    # the image moved with the maps: its bright pixels sit on the moved marker
    bright = out["image"][0] > 200
    assert bright.any() and torch.all(out["marker"][0][bright] == 1.0)
    # non-map entries pass through
    assert out["id"] == "s/000000" and out["scale"] == 2.0


def test_flip_alone_mirrors_every_map():
    s = _sample()
    out = JointAugment(AugConfig(hflip_p=1.0))(s, _gen(0))
    for key in ("image", "tof", "seg", "idx"):
        assert torch.equal(out[key], s[key].flip(-1)), key


def test_photometric_ops_touch_the_image_only():
    s = _sample()
    out = JointAugment(PHOTO)(s, _gen(5))
    assert not torch.equal(out["image"], s["image"])
    for key in ("tof", "target_mask", "source", "seg", "marker", "idx"):
        assert torch.equal(out[key], s[key]), key
    # cutout paints the ImageNet-mean colour somewhere
    colour = torch.tensor(CUTOUT_FILL, dtype=torch.uint8).view(3, 1, 1)
    cut = JointAugment(AugConfig(cutout_p=1.0))(s, _gen(5))["image"]
    assert (cut == colour).all(0).any()


def test_same_seed_same_output_and_disabled_is_identity():
    s = _sample()
    cfg = AugConfig.preset("deploy")
    aug = JointAugment(cfg)
    a, b = aug(s, _gen(7)), aug(s, _gen(7))
    for key in ("image", "tof", "seg", "idx"):
        assert torch.equal(a[key], b[key]), key
    differ = [not torch.equal(aug(s, _gen(k))["image"], a["image"]) for k in range(8, 14)]
    assert any(differ)
    none = JointAugment(AugConfig.preset("none"))(s, _gen(7))
    for key in ("image", "tof", "seg", "idx"):
        assert torch.equal(none[key], s[key]), key


def test_resize_sample_nearest_and_area():
    rng = np.random.default_rng(1)
    depth = rng.uniform(1.0, 3.0, (48, 64)).astype(np.float32)
    depth[::3] = 0.0
    arrays = {"image": rng.integers(0, 256, (48, 64, 3)).astype(np.uint8), "tof": depth,
              "target_mask": depth > 0, "seg": rng.integers(0, 6, (48, 64)).astype(np.uint8)}
    out = resize_sample(arrays, (24, 32))
    assert out["image"].shape == (24, 32, 3) and out["image"].dtype == np.uint8
    assert out["tof"].shape == (24, 32) and out["target_mask"].dtype == bool
    assert set(np.unique(out["tof"])) <= set(np.unique(depth))
    assert np.array_equal(out["target_mask"], out["tof"] > 0)
    # area on a 2x shrink is the mean of 2x2 blocks
    img = arrays["image"].astype(np.float64)
    block = img.reshape(24, 2, 32, 2, 3).mean((1, 3))
    assert np.abs(out["image"] - block).max() <= 0.5 + 1e-9
    assert resize_sample(arrays, (48, 64))["tof"] is depth


def test_config_presets_and_validation():
    deploy = to_dataclass(AugConfig, compose("aug/deploy").aug, "aug")
    assert deploy == AugConfig.preset("deploy") and deploy.enabled
    assert deploy.rotate_deg == 10.0 and deploy.scale_range == (0.85, 1.15)
    assert not AugConfig.preset("none").enabled
    with pytest.raises(ConfigError, match="rotate_p"):
        AugConfig(rotate_p=1.5)
    with pytest.raises(ConfigError, match="scale_range"):
        AugConfig(scale_range=(1.2, 0.8))
    with pytest.raises(ConfigError, match="unknown keys"):
        to_dataclass(AugConfig, {"rotation": 1.0}, "aug")
