"""The ``distill`` command line: a thin dispatcher over Hydra-composed configs.

``distill <group> <command> [positional] [key=value ...]`` composes ``conf/<config>.yaml``
with the Hydra overrides given and calls the command's ``run(cfg)``, the same function the
tests call. ``--help`` on any level lists what is there; ``--cfg`` prints the composed config
and exits. Errors about bad input (files, fields, values) print one clear line, exit code 2
(set DISTILL_DEBUG=1 for the traceback). Any other exception is a bug and shows its traceback.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass

from distill import __version__


@dataclass(frozen=True)
class Command:
    config: str  # primary config name under conf/
    target: str  # "module:function" taking the composed config, returning an exit code
    summary: str
    positional: tuple[str, ...] = ()  # leading bare arguments become these keys
    example: str = ""
    # --option [value] spellings of config keys: {"--only": ("only", "list")}; kinds:
    # "list" (a,b -> [a,b]), "value", "flag" (-> true)
    flags: tuple[tuple[str, str, str], ...] = ()
    pass_overrides: bool = False  # the target is called as fn(cfg, overrides)
    # keys given the wrong way, with what to write instead: {"runtime": "config=L+D ..."}
    hints: tuple[tuple[str, str], ...] = ()


_RUNTIME_HINT = ("runtime.* holds the runtime's values (runtime.costmap.inflation_radius=0.4); "
                 "name the configuration (conf/runtime/) with ")


COMMANDS: dict[str, dict[str, Command]] = {
    "data": {
        "synth": Command(
            "synth", "distill.data.synthetic.generate:run",
            "render a synthetic frame store (RGB, ToF, truth, teacher, labels, LiDAR, map)",
            ("out",), "distill data synth scene=glass_corridor frames=459 out=data/glass seed=1"),
        "show": Command(
            "show", "distill.data.show:run",
            "write a contact sheet PNG of frames of a frame store", ("store",),
            "distill data show data/glass frame=glass_corridor_000/120"),
        "convert-nyu": Command(
            "convert_nyu", "distill.data.convert.nyu:run",
            "convert NYU Depth V2 labelled .mat (+ official split) to a frame store", (),
            "distill data convert-nyu mat=nyu_depth_v2_labeled.mat splits=splits.mat out=data/nyu"),
        "convert-rosbag": Command(
            "convert_rosbag", "distill.data.convert.rosbag:run",
            "convert a ROS 1/ROS 2 bag (sqlite3, mcap) to a frame store", (),
            "distill data convert-rosbag bag=corridor.mcap out=data/corridor"),
        "convert-lilocbench": Command(
            "convert_lilocbench", "distill.data.convert.lilocbench:run",
            "convert a LILocBench sequence folder to a frame store", (),
            "distill data convert-lilocbench root=dynamics_0 out=data/dynamics_0"),
    },
    "train": {
        "": Command(
            "train", "distill.train.trainer:run",
            "train a student (resume, DDP under torchrun, TensorBoard, checkpoints)", (),
            "distill train data=data/demo/corridor trainer.max_steps=200 experiment=demo"),
    },
    "ablate": {
        "": Command(
            "ablate", "distill.eval.ablation:run",
            "run the ablation graph V3..V9 resumably, evaluate every phase, write the report",
            (), "distill ablate scale=smoke   |   distill ablate --dry-run --from v5",
            flags=(("--only", "only", "list"), ("--from", "from_phase", "value"),
                   ("--dry-run", "dry_run", "flag")),
            pass_overrides=True),
    },
    "label": {
        "": Command(
            "label", "distill.teachers.label:run",
            "write teacher labels into a frame store (ONNX, transformers or simulated teacher)",
            (), "distill label teacher=onnx teacher.path=models/da2_small.onnx "
                "store=data/corridor"),
    },
    "export": {
        "": Command(
            "export", "distill.export.bundle:run",
            "export a checkpoint: ONNX FP32/FP16/INT8, TensorRT engine, parity, manifest",
            (), "distill export checkpoint=runs/ablation/v9/checkpoints/best.pt benchmark=true"),
    },
    "run": {
        "": Command(
            "run", "distill.eval.replay:run",
            "replay a frame store through the fusion runtime (L, L+S, L+D, ...): costmap metrics",
            (), "distill run store=data/glass configs=[L,L+S,L+D] backend.kind=labels",
            hints=(("runtime", _RUNTIME_HINT + "configs=[L,L+D]"),)),
    },
    "sim": {
        "": Command(
            "sim", "distill.sim.closed_loop:run",
            "closed-loop corridor navigation with MPPI, one row per depth source",
            (), "distill sim sources=[gt,student] bundle=export/v9 seeds=10",
            hints=(("runtime", _RUNTIME_HINT + "config=L+D (default: source)"),)),
    },
    "eval": {
        "": Command(
            "eval", "distill.eval.evaluate:run",
            "measure a checkpoint, export bundle, saved predictions or the teacher on a split",
            (), "distill eval checkpoint=runs/default/main/checkpoints/best.pt "
                "data=data/demo/corridor"),
    },
}

GROUP_SUMMARY = {"data": "make, convert and inspect frame stores",
                 "train": "train a student",
                 "ablate": "the V3..V9 ablation pipeline and its report",
                 "label": "teacher labels for a frame store",
                 "export": "deployable bundles (ONNX, TensorRT) with parity checks",
                 "run": "the fusion runtime over recorded or synthetic data",
                 "sim": "closed-loop navigation in the synthetic world",
                 "eval": "evaluation reports (metrics.json, table, error maps)"}


def _usage() -> str:
    lines = [f"distill {__version__}: distil depth + segmentation students for indoor robots",
             "", "usage: distill <group> <command> [key=value ...] [--help] [--cfg]", "",
             "groups:"]
    for g in COMMANDS:
        lines.append(f"  {g:<10} {GROUP_SUMMARY[g]}")
        for name, cmd in COMMANDS[g].items():
            if name:
                lines.append(f"    {name:<20} {cmd.summary}")
    lines += ["", "Overrides use Hydra's syntax (key=value, group=option, +new=value).",
              "Run 'distill <group> <command> --help' for a command's options."]
    return "\n".join(lines)


def _group_usage(group: str) -> str:
    lines = [f"usage: distill {group} <command> [key=value ...]", "", "commands:"]
    lines += [f"  {n:<20} {c.summary}" for n, c in COMMANDS[group].items()]
    return "\n".join(lines)


def _command_help(group: str, name: str, cmd: Command) -> str:
    from distill.config import conf_dir

    root = conf_dir()
    pos = " ".join(f"[{p}]" for p in cmd.positional)
    lines = [f"usage: distill {group} {name} {pos} [key=value ...] [--cfg]".replace("  ", " ")
             .replace("  ", " "),
             "", cmd.summary, ""]
    if cmd.example:
        lines += ["example:", f"  {cmd.example}", ""]
    if cmd.flags:
        lines.append("options:")
        for flag, key, kind in cmd.flags:
            arg = {"list": " a,b", "value": " NAME", "flag": ""}[kind]
            lines.append(f"  {flag + arg:<20} same as {key}=...")
        lines.append("")
    groups = sorted(p.name for p in root.iterdir() if p.is_dir())
    primary = (root / f"{cmd.config}.yaml").read_text()
    used = [g for g in groups if f"- {g}:" in primary or f"- optional {g}:" in primary]
    if used:
        lines.append("config groups (choose with group=option):")
        for g in used:
            opts = sorted(p.stem for p in (root / g).glob("*.yaml"))
            lines.append(f"  {g}: {', '.join(opts)}")
        lines.append("")
    lines += [f"defaults ({root / (cmd.config + '.yaml')}):", primary.rstrip()]
    return "\n".join(lines)


def _error(msg: str) -> int:
    print(f"distill: error: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if args[0] == "--version":
        print(__version__)
        return 0
    group = args.pop(0)
    if group not in COMMANDS:
        return _error(f"unknown group {group!r}; groups: {', '.join(COMMANDS)}")
    if "" in COMMANDS[group]:  # a group that is one command: distill train key=value ...
        name = ""
    elif not args or args[0] in ("-h", "--help"):
        print(_group_usage(group))
        return 0
    else:
        name = args.pop(0)
    if name not in COMMANDS[group]:
        return _error(f"unknown command 'distill {group} {name}'; commands: "
                      f"{', '.join(COMMANDS[group])}")
    cmd = COMMANDS[group][name]
    if any(a in ("-h", "--help") for a in args):
        print(_command_help(group, name, cmd))
        return 0
    show_cfg = "--cfg" in args
    args = [a for a in args if a != "--cfg"]
    overrides, pos = [], list(cmd.positional)
    flags = {f: (key, kind) for f, key, kind in cmd.flags}
    while args:
        a = args.pop(0)
        if a in flags:
            key, kind = flags[a]
            if kind == "flag":
                overrides.append(f"{key}=true")
                continue
            if not args or args[0].startswith("-") or "=" in args[0]:
                return _error(f"{a} needs a value (e.g. {a} v5)")
            value = args.pop(0)
            overrides.append(f"{key}=[{value}]" if kind == "list" else f"{key}={value}")
            continue
        if a.startswith("-"):
            return _error(f"unknown option {a!r} (overrides are key=value; see --help)")
        if "=" not in a:
            if not pos:
                return _error(f"unexpected argument {a!r}: overrides are key=value")
            a = f"{pos.pop(0)}={a}"
        overrides.append(a)
    return _run(cmd, overrides, show_cfg)


def one_line(e: BaseException) -> str:
    """The message of a project error as one line. An error raised in a DataLoader worker
    arrives wrapped in torch's "Caught X in DataLoader worker process N. Original
    Traceback ..." text: its own last line is the message."""
    text = str(e.args[0] if isinstance(e, KeyError) and e.args else e).strip()
    if "Original Traceback" in text:
        last = [ln for ln in text.splitlines() if ln.strip()][-1]
        text = last.split(": ", 1)[1] if ": " in last and last.split(": ", 1)[0].replace(
            ".", "").replace("_", "").isalnum() else last
    return " ".join(ln.strip() for ln in text.splitlines() if ln.strip())


def _missing_value(e: Exception) -> str:
    """OmegaConf's error for a ``???`` value a command reads: the key, and how to set it."""
    import re

    key = re.search(r"full_key: (\S+)", str(e))
    name = key.group(1) if key else str(e).splitlines()[0]
    return f"{name} is required: pass {name}=..."


def _run(cmd: Command, overrides: list[str], show_cfg: bool) -> int:
    from omegaconf import OmegaConf
    from omegaconf.errors import MissingMandatoryValue

    from distill.config import check_override_types, compose
    from distill.core.errors import DistillError
    from distill.log import configure

    debug = bool(os.environ.get("DISTILL_DEBUG"))
    try:
        configure()
    except ValueError as e:
        return _error(str(e))
    for key, hint in cmd.hints:
        given = [o for o in overrides if o.lstrip("+~").split("=", 1)[0] == key]
        if given:
            return _error(f"{given[0]}: {hint}")
    try:
        cfg = compose(cmd.config, overrides)
        check_override_types(cmd.config, overrides, cfg)
    except DistillError as e:   # compose turns Hydra's errors into one-line ConfigErrors
        if debug:
            raise
        return _error(one_line(e))
    if show_cfg:
        print(OmegaConf.to_yaml(cfg))
        return 0
    module, func = cmd.target.split(":")
    fn = getattr(importlib.import_module(module), func)
    try:
        return int((fn(cfg, overrides) if cmd.pass_overrides else fn(cfg)) or 0)
    except DistillError as e:
        # the project's own errors (ConfigError, FrameStoreError, CheckpointError, ...):
        # one line naming the file or field; anything else is a bug and keeps its traceback
        if debug:
            raise
        print(f"distill: error: {one_line(e)}", file=sys.stderr)
        return e.exit_code
    except MissingMandatoryValue as e:
        if debug:
            raise
        return _error(_missing_value(e))
    except KeyboardInterrupt as e:
        # a command that stops cleanly says what it kept (the trainer: last.pt, how to
        # resume); 128 + the signal, as a shell reports it
        print(f"distill: {e or 'interrupted'}", file=sys.stderr)
        return int(getattr(e, "exit_code", 130))


if __name__ == "__main__":
    sys.exit(main())
