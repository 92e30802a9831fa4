"""The input normalisation every model of the project shares (ImageNet statistics, RGB in
[0, 1]): the student's training data, its export manifest, the runtime's backends and the
teachers. ``conf/teacher/*.yaml`` repeats the numbers for the configuration; a test keeps
them equal."""

from __future__ import annotations

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

