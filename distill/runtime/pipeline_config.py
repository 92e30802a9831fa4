"""The runtime's configuration: :class:`PipelineConfig` (one configuration of the
pipeline), :class:`RuntimeSettings` (what every named configuration starts from), the named
configurations of ``conf/runtime/`` (:data:`CONFIGS`, :func:`named_config`), their settings
as dotted names (:func:`flat_settings`, :func:`with_settings`: the ROS node's parameters)
and the calibration a depth model's output kind needs (:func:`for_model_kind`).

Apart from :mod:`distill.runtime.pipeline` so that each reads in one sitting; the pipeline
re-exports every name. PyYAML, no Hydra: the robot reads its configurations without it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from distill.core.classes import CLASS_ID, check_class_names
from distill.core.errors import InputError
from distill.core.validity import ValidityConfig
from distill.runtime.backproject import CloudConfig
from distill.runtime.calibrate import CalibrationConfig
from distill.runtime.costmap import CostmapConfig
from distill.runtime.safeguards import SafeguardConfig
from distill.runtime.supervisor import SupervisorConfig


@dataclass
class PipelineConfig:
    use_lidar: bool = True
    use_tof: bool = True        # ToF pixels in the fused depth and the costmap
    use_learned: bool = True    # learned depth fills the ToF holes
    learned_max: float = 10.0   # learned depth beyond this is not used (m)
    depth_clearing: bool = True  # depth points also clear along their rays
    full_resolution: bool = False  # fused / source images at the depth grid's resolution;
                                   # False: on the working grid (every grid_stride-th pixel,
                                   # intrinsics K / grid_stride), which is what the costmap
                                   # uses and half the frame's cost at 640x576
    class_aware: bool = False     # depth points carry their class for class-aware inflation
    validity: ValidityConfig = field(default_factory=ValidityConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    safeguards: SafeguardConfig = field(default_factory=SafeguardConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)


@dataclass
class RuntimeSettings:
    """What every named configuration starts from besides its sources (``runtime.*`` in
    ``distill run``: ``runtime.costmap.inflation_radius=0.4``, ``runtime.validity.tau=0.6``,
    ``runtime.cloud.stride=2``). Registered as a Hydra structured config by
    ``distill.config.compose``, so every value is typed and a misspelt key is refused; the
    defaults are the dataclasses' own (their one home)."""

    learned_max: float = PipelineConfig.learned_max
    depth_clearing: bool = PipelineConfig.depth_clearing
    full_resolution: bool = PipelineConfig.full_resolution
    validity: ValidityConfig = field(default_factory=ValidityConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)

    def pipeline(self, **more: Any) -> PipelineConfig:
        """A :class:`PipelineConfig` with these settings (``more``: its other fields)."""
        return PipelineConfig(learned_max=self.learned_max, depth_clearing=self.depth_clearing,
                              full_resolution=self.full_resolution, validity=self.validity,
                              cloud=self.cloud, costmap=self.costmap, **more)


# the named configurations: one YAML file each in conf/runtime/ (shipped as distill/_conf),
# read with PyYAML so that the robot needs no Hydra; each holds only what it changes
RUNTIME_CONF = Path(__file__).resolve().parents[1] / "_conf" / "runtime"
_TOP_KEYS = {"use_lidar", "use_tof", "use_learned", "class_aware", "costmap"}


def _read_named(path: Path) -> dict[str, Any]:
    """One configuration file: its flags, and costmap values with class names as keys of
    ``class_radii``."""
    spec = yaml.safe_load(path.read_text()) or {}
    if not isinstance(spec, dict) or not set(spec) <= _TOP_KEYS:
        raise InputError(f"{path}: expected a mapping with keys from {sorted(_TOP_KEYS)}, got "
                         f"{sorted(spec) if isinstance(spec, dict) else type(spec).__name__}")
    cm = dict(spec.get("costmap") or {})
    if "class_radii" in cm:
        check_class_names(cm["class_radii"], f"{path}: costmap.class_radii")
        cm["class_radii"] = {CLASS_ID[k]: float(v) for k, v in cm["class_radii"].items()}
    if cm:
        spec["costmap"] = cm
    return spec


def _named_configs() -> dict[str, dict[str, Any]]:
    if not RUNTIME_CONF.is_dir():
        raise InputError(f"{RUNTIME_CONF}: the runtime's named configurations are missing")
    return {p.stem: _read_named(p) for p in sorted(RUNTIME_CONF.glob("*.yaml"))}


CONFIGS: dict[str, dict[str, Any]] = _named_configs()


def named_config(name: str, base: PipelineConfig | None = None) -> PipelineConfig:
    if name not in CONFIGS:
        raise InputError(f"runtime configuration {name!r}: one of {list(CONFIGS)}")
    spec = dict(CONFIGS[name])
    base = base or PipelineConfig()
    cm = spec.pop("costmap", None)
    cfg = replace(base, **spec)
    if cm:
        if "inflation_radius" in cm:   # a smaller radius also bounds the inscribed one
            cm = {**cm, "inscribed_radius": min(base.costmap.inscribed_radius,
                                                cm["inflation_radius"])}
        cfg = replace(cfg, costmap=replace(base.costmap, **cm))
    return cfg


# the sections of a PipelineConfig a setting may change (its sources and class_aware are the
# named configuration's own); mappings (class radii) come from the named files only
_SECTIONS = ("validity", "calibration", "cloud", "costmap", "safeguards", "supervisor")
_OWN = ("use_lidar", "use_tof", "use_learned", "class_aware")


def flat_settings(cfg: PipelineConfig) -> dict[str, Any]:
    """Every value of ``cfg`` a setting may change, under its dotted name
    (``costmap.inflation_radius``, ``safeguards.persistence``, ``learned_max``): what the ROS
    node declares as parameters, ROS 2's nested-parameter names. Tuples become lists; a
    ``None`` (off / automatic) stays ``None``."""
    out: dict[str, Any] = {}
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if f.name in _OWN:
            continue
        if f.name in _SECTIONS:
            for g in fields(value):
                v = getattr(value, g.name)
                if g.name != "class_radii":
                    out[f"{f.name}.{g.name}"] = list(v) if isinstance(v, tuple) else v
        else:
            out[f.name] = value
    return out


def with_settings(cfg: PipelineConfig, values: dict[str, Any], where: str) -> PipelineConfig:
    """``cfg`` with dotted ``values`` (the names of :func:`flat_settings`) applied. An unknown
    name or a value of the wrong kind is a ``ValueError`` naming ``where`` and the key; each
    section's own checks run on the result."""
    known = flat_settings(cfg)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise InputError(f"{where}: unknown settings {unknown}; known: {sorted(known)}")
    sections: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, v in values.items():
        old = known[key]
        if old is not None and v is not None:
            number = isinstance(old, float) and isinstance(v, int) and not isinstance(v, bool)
            if not number and type(v) is not type(old):
                raise InputError(f"{where}: {key} must be a {type(old).__name__} like {old!r}, "
                                 f"got {v!r}")
            if number:
                v = float(v)
        section, _, name = key.rpartition(".")
        if section:
            current = getattr(getattr(cfg, section), name)
            sections.setdefault(section, {})[name] = \
                tuple(v) if isinstance(current, tuple) or (
                    isinstance(v, list) and current is None) else v
        else:
            top[key] = v
    try:
        return replace(cfg, **top, **{s: replace(getattr(cfg, s), **kv)
                                      for s, kv in sections.items()})
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}: {e}") from None



def for_model_kind(cfg: PipelineConfig, kind: str) -> PipelineConfig:
    """``cfg`` with the calibration fitted for a depth model of output ``kind``. A relative
    model's own scale changes every frame (Depth Anything), so it gets no temporal filter and
    no gate."""
    if cfg.calibration.kind == kind:
        return cfg
    cal = replace(cfg.calibration, kind=kind)
    if kind != "metric_depth":
        cal = replace(cal, smoothing=1.0, gate_ratio=None)
    return replace(cfg, calibration=cal)
