"""How the student's encoder is trained (``trainer.encoder_init``, ``freeze_encoder_epochs``,
``encoder_lr_mult``): frozen first and at a lower lr when it starts from weights, trained
from the first step when it starts at random."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig

from distill.config import ConfigError


@dataclass
class EncoderPlan:
    """How the encoder is trained: frozen epochs and its lr multiplier, and why."""

    init: str            # pretrained | random
    source: str | None   # where its weights come from (model.pretrained / init_from)
    freeze_epochs: int
    lr_mult: float

    def __str__(self) -> str:
        if self.init == "random":
            return (f"encoder: random init -> trained from step 0 at lr x{self.lr_mult:g} "
                    f"(freezing and trainer.encoder_lr_mult apply to an encoder with weights: "
                    f"model.pretrained, init_from, or trainer.encoder_init=pretrained)")
        return (f"encoder: weights from {self.source} -> frozen for {self.freeze_epochs} "
                f"epoch(s), then lr x{self.lr_mult:g}")


def encoder_plan(cfg: DictConfig, tc: Any) -> EncoderPlan:
    """The paper freezes a *pretrained* encoder for its first epochs so the new decoders can
    settle, and trains it at 0.1x the decoder lr. A randomly initialised encoder gains
    nothing from either: it is trained from the first step at the decoders' lr.

    ``trainer.encoder_init``: ``auto`` decides from ``model.pretrained`` and ``init_from``
    (weights from somewhere -> pretrained); ``pretrained`` / ``random`` force the rule."""
    if tc.encoder_init not in ("auto", "pretrained", "random"):
        raise ConfigError(f"trainer.encoder_init: expected auto, pretrained or random, got "
                          f"{tc.encoder_init!r}")
    source = None
    if cfg.model.get("pretrained"):
        source = f"model.pretrained={cfg.model.pretrained}"
    elif cfg.get("init_from"):
        source = f"init_from={cfg.init_from}"
    pretrained = source is not None if tc.encoder_init == "auto" else \
        tc.encoder_init == "pretrained"
    if not pretrained:
        return EncoderPlan("random", source, 0, 1.0)
    return EncoderPlan("pretrained", source or "trainer.encoder_init=pretrained",
                       int(tc.freeze_encoder_epochs), float(tc.encoder_lr_mult))
