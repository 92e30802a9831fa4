"""Decoder registry: a decoder family is chosen by name in the model config
(``decoder: transposed_conv``), never by an if-chain over names.

A registered decoder is a module class built as ``cls(encoder_channels, decoder_channels)``:
``encoder_channels`` are the backbone's widths at strides 4, 8, 16, 32, ``decoder_channels``
its own widths. Its ``forward(features)`` takes the four features and returns a stride-4 map
of ``out_channels`` (an attribute) channels, on which the student puts its heads.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from torch import nn

from distill.config import ConfigError
from distill.core.errors import InputError

M = TypeVar("M", bound=type[nn.Module])

_DECODERS: dict[str, type[nn.Module]] = {}


def register_decoder(name: str) -> Callable[[M], M]:
    """Class decorator: register a decoder family under ``name``."""

    def add(cls: M) -> M:
        if name in _DECODERS and _DECODERS[name] is not cls:
            raise InputError(f"decoder {name!r} is already registered by "
                             f"{_DECODERS[name].__qualname__}")
        _DECODERS[name] = cls
        return cls

    return add


def get_decoder(name: str) -> type[nn.Module]:
    """The decoder class registered as ``name``; ConfigError listing the known names."""
    try:
        return _DECODERS[name]
    except KeyError:
        raise ConfigError(f"model.decoder: unknown decoder {name!r}; known decoders are "
                          f"{list_decoders()}") from None


def list_decoders() -> list[str]:
    """Names of the registered decoder families, sorted."""
    return sorted(_DECODERS)
