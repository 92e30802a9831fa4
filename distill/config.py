"""Config helpers: find ``conf/``, compose a command's config with Hydra, and turn config
sections into typed dataclasses (unknown keys are an error naming the section)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

T = TypeVar("T")


class ConfigError(ValueError):
    """A config section holds an unknown key or a value of the wrong kind."""


def conf_dir() -> Path:
    """The Hydra config folder: $DISTILL_CONF_DIR, else the package's ``_conf`` (the
    repository's ``conf/``: a symlink in a checkout, a copy in an installed wheel)."""
    env = os.environ.get("DISTILL_CONF_DIR")
    path = Path(env) if env else Path(__file__).resolve().parent / "_conf"
    if not path.is_dir():
        raise ConfigError(f"config folder {path} not found: set DISTILL_CONF_DIR to a copy "
                          f"of the repository's conf/")
    return path


def _register_structured() -> None:
    """Structured configs whose defaults live in dataclasses (``/runtime_settings``: the
    runtime's settings, used by conf/run.yaml as ``runtime``)."""
    from hydra.core.config_store import ConfigStore

    from distill.runtime.pipeline import RuntimeSettings

    ConfigStore.instance().store(name="runtime_settings", node=RuntimeSettings)


def compose(config_name: str, overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with Hydra overrides (the CLI and tests share it)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    _register_structured()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = hydra_compose(config_name=config_name, overrides=list(overrides))
    GlobalHydra.instance().clear()
    return cfg


def to_dataclass(cls: type[T], section: Any, where: str) -> T:
    """Build dataclass ``cls`` from a config mapping; missing keys keep their defaults."""
    if section is None:
        return cls()
    if isinstance(section, DictConfig):
        section = OmegaConf.to_container(section, resolve=True)
    if dataclasses.is_dataclass(section):
        return section  # type: ignore[return-value]
    if not isinstance(section, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(section).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(section) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; known keys are {sorted(names)}")
    return cls(**section)


def as_size(value: Any, where: str) -> tuple[int, int] | None:
    """A ``[height, width]`` config value as a tuple of ints (None stays None)."""
    if value is None:
        return None
    try:
        h, w = (int(v) for v in value)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: expected [height, width], got {value!r}") from e
    return h, w
