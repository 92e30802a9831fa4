"""Every default that lives in two homes, a dataclass and a YAML file, agrees.

The YAML files are what the commands compose and what ``--help`` shows, with comments; the
dataclasses are what the library and the robot (no Hydra) build. Both stay, so every pair
is checked here: the YAML section lists exactly the dataclass's fields, and a default file
holds the dataclass's default values. A discovery test keeps the table complete: a YAML
section that looks like a dataclass must be listed.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from typing import Any

import pytest
import yaml

import distill
from distill.config import compose, conf_dir

# (config to compose, dotted section, dataclass, whether its values are the defaults[, keys
# the command itself reads beside the dataclass's])
PAIRS: list[tuple] = [
    ("train", "trainer", "distill.train.trainer:TrainerConfig", True),
    ("dataset/default", "dataset", "distill.data.dataset:DatasetConfig", True),
    ("dataset/default", "dataset.hybrid", "distill.data.hybrid:HybridConfig", True),
    ("dataset/default", "dataset.loader", "distill.data.dataset:LoaderConfig", True),
    ("loss/default", "loss", "distill.losses.objective:LossConfig", True),
    ("model/efficientvit_b1", "model", "distill.models.student:StudentConfig", True),
    ("model/mobilenetv3_small", "model", "distill.models.student:StudentConfig", False),
    ("aug/none", "aug", "distill.data.augment:AugConfig", True),
    ("aug/deploy", "aug", "distill.data.augment:AugConfig", False),
    ("calibration/default", "calibration", "distill.runtime.calibrate:CalibrationConfig", True),
    ("safeguards/default", "safeguards", "distill.runtime.safeguards:SafeguardConfig", True),
    ("supervisor/default", "supervisor", "distill.runtime.supervisor:SupervisorConfig", True),
    ("supervisor/on", "supervisor", "distill.runtime.supervisor:SupervisorConfig", False),
    ("safeguards/off", "safeguards", "distill.runtime.safeguards:SafeguardConfig", False),
    ("rgb/default", "rgb", "distill.data.synthetic.rgb:RgbConfig", True),
    ("tof/femto_bolt", "tof", "distill.data.synthetic.tof:TofConfig", True),
    ("teacher_sim/relative_depth", "teacher_sim",
     "distill.data.synthetic.teacher:TeacherSimConfig", True),
    ("teacher_sim/relative_disparity", "teacher_sim",
     "distill.data.synthetic.teacher:TeacherSimConfig", False),
    ("teacher/onnx", "teacher.input", "distill.teachers.base:TeacherInput", False),
    ("teacher/hf", "teacher.input", "distill.teachers.base:TeacherInput", False),
    ("convert_lilocbench", "", "distill.data.convert.lilocbench:LilocOptions", True,
     {"root", "out"}),
    ("convert_nyu", "", "distill.data.convert.nyu:NyuOptions", True, {"mat", "splits", "out"}),
    ("convert_nyu", "camera", "distill.data.framestore:Camera", False),
    ("convert_rosbag", "", "distill.data.convert.rosbag:RosbagOptions", True, {"bag", "out"}),
    ("convert_rosbag", "topics", "distill.data.convert.rosbag:RosbagTopics", True),
    *[(f"scene/{name}", "scene", f"distill.data.synthetic.scenes:{cls}",
       name != "nav_corridor_pillars",
       {"name"}) for name, cls in [("corridor", "CorridorConfig"),
                                   ("glass_corridor", "GlassCorridorConfig"),
                                   ("lobby", "LobbyConfig"), ("rooms", "RoomsConfig"),
                                   ("nav_corridor", "NavCorridorConfig"),
                                   ("nav_corridor_pillars", "NavCorridorConfig")]],
    ("scene/hazard_route", "scene", "distill.data.synthetic.hazard_route:HazardRouteConfig",
     True, {"name"}),
    ("eval", "metrics", "distill.eval.evaluate:EvalConfig", True),
    ("export", "int8", "distill.export.int8:Int8Config", True),
    *[("export", f"parity.{level}", "distill.export.parity:ParityThresholds", False)
      for level in ("fp32", "fp16", "int8", "engine")],   # no dataclass defaults: one home
    ("sim", "robot", "distill.sim.robot:RobotConfig", True),
    ("sim", "mppi", "distill.sim.controller:MppiConfig", True),
    ("sim", "planner", "distill.sim.planner:PlannerConfig", True),
    ("sim", "episode", "distill.sim.episode:EpisodeConfig", True),
    ("synth", "rig", "distill.data.synthetic.rig:RigConfig", True),
    ("synth", "trajectory", "distill.data.synthetic.trajectory:TrajectoryConfig", True),
    ("stack/none", "stack", "distill.eval.stacks:StackSpec", True),
    ("run", "semantics.trigger", "distill.runtime.trigger:TriggerConfig", True),
    ("run", "semantics.sim", "distill.data.synthetic.detector:SimDetectorConfig", True),
    ("stack/P1", "stack", "distill.eval.stacks:StackSpec", False),
    ("stack/P2", "stack", "distill.eval.stacks:StackSpec", False),
    ("stack/P3", "stack", "distill.eval.stacks:StackSpec", False),
    ("stack/P4", "stack", "distill.eval.stacks:StackSpec", False),
]


def _cls(path: str) -> type:
    mod, name = path.split(":")
    return getattr(importlib.import_module(mod), name)


def _section(config: str, dotted: str) -> dict[str, Any]:
    from omegaconf import OmegaConf

    node = compose(config)
    for part in dotted.split(".") if dotted else ():
        node = node[part]
    return OmegaConf.to_container(node, resolve=False)


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def _mismatches(section: dict[str, Any], cls: type, values: bool, where: str) -> list[str]:
    """What differs between a YAML section and dataclass ``cls``: keys, and with ``values``
    the defaults (nested dataclasses recursively; ``${...}`` interpolations are not
    compared; ``???``, a value the user must give, stands for a ``None`` default)."""
    fields = [f.name for f in dataclasses.fields(cls)]
    out = []
    extra, missing = sorted(set(section) - set(fields)), sorted(set(fields) - set(section))
    if extra:
        out.append(f"{where}: keys not in {cls.__name__}: {extra}")
    if missing:
        out.append(f"{where}: fields of {cls.__name__} not in the YAML: {missing}")
    default = cls() if values else None
    for name in fields:
        if name not in section:
            continue
        got = section[name]
        want = getattr(default, name) if default is not None else None
        if want == {} and isinstance(got, dict):
            continue   # a nested section with its own dataclass: its own row of PAIRS
        if dataclasses.is_dataclass(want) and isinstance(got, dict):
            out += _mismatches(got, type(want), values, f"{where}.{name}")
        elif values and not (isinstance(got, str) and got.startswith("${")) \
                and not (got == "???" and want is None) and _plain(got) != _plain(want):
            out.append(f"{where}.{name}: YAML {got!r}, dataclass {want!r}")
    return out


@pytest.mark.parametrize("pair", PAIRS, ids=[f"{p[0]}:{p[1] or '<top>'}" for p in PAIRS])
def test_yaml_and_dataclass_agree(pair):
    config, dotted, cls, values = pair[:4]
    own = pair[4] if len(pair) > 4 else set()
    section = {k: v for k, v in _section(config, dotted).items() if k not in own}
    assert _mismatches(section, _cls(cls), values, f"{config}:{dotted}") == []


def _dataclasses() -> dict[str, set[str]]:
    """Every dataclass of the package: its fields (the ROS node and entry points aside)."""
    found = {}
    for m in pkgutil.walk_packages(distill.__path__, "distill."):
        if m.name.endswith(("__main__", "ros_node", "hf_teacher")):
            continue
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, type) and dataclasses.is_dataclass(obj) \
                    and obj.__module__ == mod.__name__:
                found[f"{mod.__name__}:{name}"] = {f.name for f in dataclasses.fields(obj)}
    return found


def _sections(tree: Any, path: tuple[str, ...] = ()):
    if isinstance(tree, dict):
        yield path, {k for k in tree if k != "defaults"}
        for k, v in tree.items():
            if isinstance(v, dict):
                yield from _sections(v, path + (k,))


def test_every_pair_is_listed():
    """A YAML section whose keys are (nearly) a dataclass's fields is a second home of its
    defaults and must be a row of PAIRS. The runtime's named configurations (checked by
    test_runtime_pipeline) and the scales' budgets (partial overrides) hold only changes."""
    listed = set()
    for config, dotted, *_ in PAIRS:
        parts = tuple(p for p in dotted.split(".") if p)
        if "/" in config:   # a group option composes under its group's name
            parts = parts[1:]
        listed.add((config, parts))
    classes = _dataclasses()
    root = conf_dir()
    unlisted = []
    for f in sorted(root.rglob("*.yaml")):
        rel = f.relative_to(root).with_suffix("").as_posix()
        if rel.split("/")[0] in ("runtime", "scale", "recipe"):
            continue
        for path, keys in _sections(yaml.safe_load(f.read_text()) or {}):
            if len(keys) < 3:
                continue
            for cls, fields in classes.items():
                both = len(keys & fields)
                if both >= 0.8 * len(keys) and both >= 0.8 * len(fields) \
                        and (rel, path) not in listed:
                    unlisted.append(f"{rel}.yaml:{'.'.join(path) or '<top>'} ~ {cls}")
    assert unlisted == []
