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


def runtime_base(cfg: Any, command: str) -> Any:
    """The :class:`~distill.runtime.pipeline.PipelineConfig` every named runtime
    configuration starts from, built from a composed ``distill run`` / ``distill sim``
    config: ``runtime`` (validity, cloud, costmap:
    :class:`~distill.runtime.pipeline.RuntimeSettings`), ``safeguards`` and ``calibration``.
    A named configuration's own file (conf/runtime/) applies on top of it: ``Base``'s 0.09 m
    inflation wins over ``runtime.costmap.inflation_radius``. Errors name ``<command>.<key>``."""
    from distill.core.validity import ValidityConfig
    from distill.runtime.backproject import CloudConfig
    from distill.runtime.calibrate import CalibrationConfig
    from distill.runtime.costmap import CostmapConfig
    from distill.runtime.pipeline import RuntimeSettings
    from distill.runtime.safeguards import SafeguardConfig

    guard = to_dataclass(SafeguardConfig, cfg.get("safeguards") or None, f"{command}.safeguards")
    cal = to_dataclass(CalibrationConfig, cfg.get("calibration") or None,
                       f"{command}.calibration")
    rt = cfg.get("runtime")
    if rt is None:
        settings = RuntimeSettings()
    else:
        rt = OmegaConf.to_container(rt, resolve=True) if not isinstance(rt, dict) else rt
        where = f"{command}.runtime"
        try:
            settings = RuntimeSettings(
                **{k: v for k, v in rt.items() if k not in ("validity", "cloud", "costmap")},
                validity=to_dataclass(ValidityConfig, rt.get("validity"), f"{where}.validity"),
                cloud=to_dataclass(CloudConfig, rt.get("cloud"), f"{where}.cloud"),
                costmap=to_dataclass(CostmapConfig, rt.get("costmap"), f"{where}.costmap"))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{where}: {e}") from None
    return settings.pipeline(safeguards=guard, calibration=cal)


def as_size(value: Any, where: str) -> tuple[int, int] | None:
    """A ``[height, width]`` config value as a tuple of ints (None stays None)."""
    if value is None:
        return None
    try:
        h, w = (int(v) for v in value)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: expected [height, width], got {value!r}") from e
    return h, w
