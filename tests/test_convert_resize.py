"""Shared converter helpers: resampling (distill.data.resize), intrinsics, thinning."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from distill.config import ConfigError
from distill.data.augment import resize_sample
from distill.data.convert import (
    ConvertReport,
    camera_from_intrinsics,
    check_common_options,
    thin_frames,
)
from distill.data.framestore import Camera, FrameStoreError
from distill.data.resize import resize_image, resize_nearest, scale_camera


def test_resize_nearest_picks_the_pixel_under_each_centre():
    a = np.arange(8, dtype=np.float32)[None].repeat(3, 0)            # value = column
    # 8 -> 4 columns: centres of the output pixels sit at source x = 1.5, 3.5, ...: by the
    # pixel-centre rule floor((j + 0.5) * 2) = 1, 3, 5, 7 (cv2.INTER_NEAREST gives 0, 2, 4, 6)
    np.testing.assert_array_equal(resize_nearest(a, (3, 4))[0], [1, 3, 5, 7])
    # 8 -> 3: floor((j + 0.5) * 8 / 3) = 1, 4, 6
    np.testing.assert_array_equal(resize_nearest(a, (3, 3))[0], [1, 4, 6])


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.bool_])
@pytest.mark.parametrize("shape", [(5, 7), (5, 7, 1), (5, 7, 3)])
def test_resize_nearest_keeps_dtype_channels_and_values(dtype, shape):
    rng = np.random.default_rng(0)
    a = (rng.integers(0, 2, shape) if dtype is np.bool_ else rng.integers(0, 60000, shape))
    a = a.astype(dtype)
    out = resize_nearest(a, (10, 3))
    assert out.dtype == a.dtype and out.shape == (10, 3, *shape[2:])
    rows = np.floor((np.arange(10) + 0.5) * 5 / 10).astype(int)
    cols = np.floor((np.arange(3) + 0.5) * 7 / 3).astype(int)
    np.testing.assert_array_equal(out, a[rows][:, cols])
    assert resize_nearest(a, (5, 7)) is a


def test_resize_nearest_rejects_what_opencv_would_change():
    with pytest.raises(ValueError, match="dtype int64"):
        resize_nearest(np.zeros((4, 4), np.int64), (2, 2))           # cv2 returns int32
    with pytest.raises(ValueError, match="positive"):
        resize_nearest(np.zeros((4, 4), np.uint8), (0, 2))


def test_resize_image_area_when_shrinking_linear_otherwise():
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (8, 12, 3)).astype(np.uint8)
    small = resize_image(img, (4, 6))                                # 2x2 block means
    block = img.astype(np.float64).reshape(4, 2, 6, 2, 3).mean((1, 3))
    assert np.abs(small - block).max() <= 0.5 + 1e-9
    big = resize_image(img, (16, 24))
    np.testing.assert_array_equal(big, cv2.resize(img, (24, 16), interpolation=cv2.INTER_LINEAR))
    mixed = resize_image(img, (4, 24))                               # one side grows: linear
    np.testing.assert_array_equal(mixed, cv2.resize(img, (24, 4),
                                                    interpolation=cv2.INTER_LINEAR))
    assert resize_image(img[..., :1], (4, 6)).shape == (4, 6, 1)


def test_resize_sample_uses_the_shared_functions():
    rng = np.random.default_rng(3)
    arrays = {"image": rng.integers(0, 256, (12, 16, 3)).astype(np.uint8),
              "tof": rng.uniform(0, 4, (12, 16)).astype(np.float32),
              "target_mask": rng.integers(0, 2, (12, 16)).astype(bool)}
    for size in ((6, 8), (18, 24)):
        out = resize_sample(arrays, size)
        np.testing.assert_array_equal(out["image"], resize_image(arrays["image"], size))
        np.testing.assert_array_equal(out["tof"], resize_nearest(arrays["tof"], size))
        assert out["target_mask"].dtype == bool


def test_scale_camera_pixel_centres():
    cam = Camera(640, 480, 500.0, 510.0, 319.5, 239.5)               # centre of the image
    half = scale_camera(cam, (240, 320))
    assert (half.width, half.height) == (320, 240)
    assert half.fx == 250.0 and half.fy == 255.0
    assert half.cx == pytest.approx(159.5) and half.cy == pytest.approx(119.5)  # still centred


def test_camera_from_intrinsics_schemas_and_errors():
    want = Camera(8, 6, 5.0, 5.5, 3.5, 2.5)
    assert camera_from_intrinsics({"fx": 5, "fy": 5.5, "cx": 3.5, "cy": 2.5, "width": 8,
                                   "height": 6}, "f") == want
    K = [5.0, 0, 3.5, 0, 5.5, 2.5, 0, 0, 1]
    assert camera_from_intrinsics({"K": K, "image_width": 8, "image_height": 6}, "f") == want
    rows = {"camera_matrix": {"rows": 3, "cols": 3, "data": K}}
    notes: list[str] = []
    assert camera_from_intrinsics(rows, "cam.yaml", (6, 8), notes=notes) == want
    assert notes == ["cam.yaml: no width/height; the image size 8x6 is used"]
    with pytest.raises(FrameStoreError, match="cam.yaml: intrinsics are for 8x6 but the images "
                                              "are 4x3; use the rgb camera"):
        camera_from_intrinsics({"k": K, "width": 8, "height": 6}, "cam.yaml", (3, 4),
                               hint="use the rgb camera")
    with pytest.raises(ConfigError, match="x.intrinsics: expected fx, fy, cx, cy or K"):
        camera_from_intrinsics({"fx": 1}, "x.intrinsics", (6, 8), error=ConfigError)
    with pytest.raises(FrameStoreError, match="/info: focal lengths must be positive"):
        camera_from_intrinsics({"k": [0.0] * 9}, "/info", (6, 8))
    with pytest.raises(FrameStoreError, match="width and height are missing"):
        camera_from_intrinsics({"K": K}, "f")


def test_thin_frames_and_common_options():
    report = ConvertReport("t", "src", "out")
    assert thin_frames(list(range(10)), 3, None, report) == [0, 3, 6, 9]
    assert thin_frames(list(range(10)), 2, 3, report) == [0, 2, 4]
    assert dict(report.dropped) == {"every_n": 6 + 5, "max_frames": 2}
    check_common_options("c", "skip", 2, 5, 0.001)
    for kwargs, match in (({"on_error": "drop"}, "c: on_error"), ({"every_n": 0}, "c: every_n"),
                          ({"max_frames": 0}, "c: max_frames"),
                          ({"depth_scale": 0.0}, "c: depth_scale"),
                          ({"depth_scale": float("nan")}, "c: depth_scale")):
        args = {"on_error": "raise", "every_n": 1, "max_frames": None, "depth_scale": 1.0}
        args.update(kwargs)
        with pytest.raises(ConfigError, match=match):
            check_common_options("c", **args)
