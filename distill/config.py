"""Config helpers: find ``conf/``, compose a command's config with Hydra, and turn config
sections into typed dataclasses (unknown keys are an error naming the section)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

from distill.core.errors import ConfigError, InputError  # noqa: F401  (ConfigError: re-exported)

T = TypeVar("T")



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
    """Compose ``conf/<config_name>.yaml`` with Hydra overrides (the CLI and tests share it).
    Hydra's and OmegaConf's errors become one-line :class:`ConfigError` s that name the key
    or option and what exists (with the closest spelling)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    _register_structured()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides))
    except (HydraException, OmegaConfBaseException) as e:
        retry = _mapping_overrides(e, config_name, list(overrides))
        if retry is not None:
            return compose(config_name, retry)
        raise ConfigError(_explain(e, config_name, list(overrides))) from None
    finally:
        GlobalHydra.instance().clear()
    return cfg


def _mapping_overrides(e: Exception, config_name: str, overrides: list[str]
                       ) -> list[str] | None:
    """``key={a: 1}`` on a mapping of the config (``metrics.regions={floor: [0.3, 2.5]}``)
    adds keys, which Hydra refuses without ``++``: the overrides with ``++key=...``, or None
    where the key is not a mapping of the config."""
    import re

    from omegaconf import OmegaConf

    bad = re.search(r"Could not override '([^']+)'", str(e))
    if not bad:
        return None
    key = bad.group(1)
    mine = [o for o in overrides if o.split("=", 1)[0] == key and "=" in o]
    if not mine or not mine[0].split("=", 1)[1].lstrip().startswith("{"):
        return None
    try:
        base = compose(config_name, [o for o in overrides if o not in mine])
    except ConfigError:
        return None
    if not isinstance(OmegaConf.select(base, key), DictConfig):
        return None
    return [f"++{o}" if o in mine else o for o in overrides]


def _closest(word: str, choices: list[str], prefix: str = "") -> str:
    """`` (did you mean X?)`` for the closest of ``choices``, or nothing."""
    import difflib

    near = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    return f" (did you mean {prefix}{near[0]}?)" if near else ""


def group_options(group: str) -> list[str]:
    """The options of config group ``group`` (conf/<group>/*.yaml)."""
    return sorted(p.stem for p in (conf_dir() / group).glob("*.yaml"))


def check_option(group: str, name: str, where: str) -> None:
    """A ``ConfigError`` naming ``where`` unless ``name`` is an option of ``group``."""
    options = group_options(group)
    if name not in options:
        raise ConfigError(f"{where}: unknown {group} {name!r}{_closest(name, options)}; "
                          f"conf/{group}/ has {', '.join(options)}")


def _explain(e: Exception, config_name: str, overrides: list[str]) -> str:
    """One line for a Hydra / OmegaConf composition error."""
    import re

    text = str(e)
    first = text.strip().splitlines()[0] if text.strip() else type(e).__name__
    missing = re.search(r"Could not find '([^']+)/([^'/]+)'", text)
    if missing:
        group, option = missing.groups()
        options = group_options(group)
        return (f"{group}={option}: no such option{_closest(option, options)}; "
                f"conf/{group}/ has {', '.join(options)}")
    if "Cannot find primary config" in text:
        return f"{config_name}: no such config in {conf_dir()}"
    bad = re.search(r"Could not override '([^']+)'", text)
    if bad:
        return _unknown_key(bad.group(1), config_name, overrides)
    if "Error parsing override" in text:
        given = re.search(r"Error parsing override '([^']*)'", text)
        what = given.group(1) if given else first
        return (f"override {what!r}: not Hydra's syntax (key=value, group=option, "
                f"+new_key=value; quote lists and strings with spaces)")
    key = re.search(r"full_key: (\S+)", text)
    if key:
        return f"{key.group(1)}: {first}"
    return first


def _unknown_key(key: str, config_name: str, overrides: list[str]) -> str:
    """``unknown key a.b; did you mean a.c?``, from the keys next to it in the config."""
    from omegaconf import OmegaConf

    others = [o for o in overrides if o.lstrip("+~").split("=", 1)[0] != key]
    parent, _, leaf = key.rpartition(".")
    try:
        base = compose(config_name, others)
        node = OmegaConf.select(base, parent) if parent else base
        keys = [str(k) for k in node.keys()] if isinstance(node, DictConfig) else []
    except ConfigError:
        keys = []
    hint = _closest(leaf, keys, parent + "." if parent else "")
    known = "" if hint or not keys else f" (keys of {parent or config_name}: " \
        f"{', '.join(keys[:12])}{', ...' if len(keys) > 12 else ''})"
    return f"unknown key {key}{hint}{known}; a new key would need +{key}=..."


def check_override_types(config_name: str, overrides: list[str], cfg: DictConfig) -> None:
    """Each ``key=value`` override must keep the kind of its default: an integer stays an
    integer (``frames=abc`` is refused naming ``frames``), a number a number, a flag a flag,
    a list a list, a mapping a mapping. Defaults of ``None`` or ``???`` take anything."""
    from omegaconf import OmegaConf

    plain = [o for o in overrides if "=" in o and not o.startswith(("+", "~"))]
    groups = {p.name for p in conf_dir().iterdir() if p.is_dir()}
    values = [o for o in plain if o.split("=", 1)[0] not in groups]
    if not values:
        return
    base = compose(config_name, [o for o in overrides if o not in values])
    for o in values:
        key = o.split("=", 1)[0]
        old = OmegaConf.select(base, key, default=None, throw_on_missing=False)
        if old is None or isinstance(old, str):
            continue
        new = OmegaConf.select(cfg, key, default=None, throw_on_missing=False)
        if isinstance(new, str) and new.startswith("${"):
            continue
        kinds = [(bool, "true or false"), (int, "an integer"), (float, "a number"),
                 (DictConfig, "a mapping {k: v}")]
        from omegaconf import ListConfig

        kinds.insert(3, (ListConfig, "a list [a, b]"))
        for kind, words in kinds:
            if isinstance(old, kind):
                ok = isinstance(new, kind) and not (kind is int and isinstance(new, bool))
                if kind is float:
                    ok = isinstance(new, (int, float)) and not isinstance(new, bool)
                if new is not None and not ok:
                    shown = OmegaConf.to_container(old) if isinstance(
                        old, (DictConfig, ListConfig)) else old
                    shown = str(shown).replace("'", "")
                    raise ConfigError(f"{o}: {key} must be {words} (its default is "
                                      f"{shown})")
                break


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
    :class:`~distill.runtime.pipeline.RuntimeSettings`), ``safeguards``, ``calibration`` and
    ``supervisor``.
    A named configuration's own file (conf/runtime/) applies on top of it: ``Base``'s 0.09 m
    inflation wins over ``runtime.costmap.inflation_radius``. Errors name ``<command>.<key>``."""
    from distill.core.validity import ValidityConfig
    from distill.runtime.backproject import CloudConfig
    from distill.runtime.calibrate import CalibrationConfig
    from distill.runtime.costmap import CostmapConfig
    from distill.runtime.pipeline import RuntimeSettings
    from distill.runtime.safeguards import SafeguardConfig
    from distill.runtime.supervisor import SupervisorConfig

    sup = to_dataclass(SupervisorConfig, cfg.get("supervisor") or None, f"{command}.supervisor")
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
    return settings.pipeline(safeguards=guard, calibration=cal, supervisor=sup)


def as_size(value: Any, where: str) -> tuple[int, int] | None:
    """A ``[height, width]`` config value as a tuple of ints (None stays None)."""
    if value is None:
        return None
    try:
        h, w = (int(v) for v in value)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: expected [height, width], got {value!r}") from e
    return h, w
