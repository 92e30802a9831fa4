"""``distill ablate``: the ablation graph (``recipes/ablation.yaml``) as a resumable plan.

Each phase trains one recipe in ``runs/<experiment>/<phase>/`` after the phases it names in
``after``, then is evaluated on the validation split of every ``eval_roles`` role
(``<phase>/eval/<role>/metrics.json``); the report (:mod:`distill.eval.report`) is written
at the end. ``<phase>/phase.json`` records the phase's fingerprint and status:

- fingerprint: the sha256 of the phase's resolved training config (minus settings that do
  not change results: progress bars, run folders) and of its dependencies' fingerprints,
  so editing a recipe changes that phase and everything downstream of it, nothing else;
- status ``running`` -> ``trained`` -> ``done``.

Plan per phase: ``skip`` (done, same fingerprint), ``resume`` (same fingerprint, not done:
training continues from ``last.pt``, evaluation is redone), ``run`` (nothing there) or
``rerun`` (another fingerprint: the old folder moves to ``<experiment>/.replaced/``). A
killed pipeline run again therefore finishes with the results of an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf

from distill.config import ConfigError, compose, conf_dir
from distill.runtime.backend import read_yaml

log = logging.getLogger(__name__)

ABLATE_KEYS = ("graph", "only", "from_phase", "dry_run", "overwrite")
# settings that change neither the weights nor the metrics
NEUTRAL_KEYS = ("trainer.progress", "run_dir", "runs_root", "data_root", "resume",
                "trainer.image_every_steps", "trainer.log_every_steps",
                "dataset.loader.num_workers")


@dataclass
class Phase:
    name: str
    recipe: str
    after: list[str] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)


@dataclass
class Graph:
    phases: dict[str, Phase]
    eval_roles: list[str]
    eval_split: str
    teacher: bool
    report: dict[str, Any]
    path: Path

    def order(self) -> list[str]:
        """Phases in dependency order (declaration order among independent ones)."""
        done: list[str] = []
        visiting: set[str] = set()

        def visit(name: str, chain: tuple[str, ...]) -> None:
            if name in done:
                return
            if name in visiting:
                raise ConfigError(f"{self.path}: dependency cycle {' -> '.join(chain + (name,))}")
            visiting.add(name)
            for dep in self.phases[name].after:
                visit(dep, chain + (name,))
            visiting.discard(name)
            done.append(name)

        for name in self.phases:
            visit(name, ())
        return done

    def downstream(self, name: str) -> set[str]:
        out = {name}
        changed = True
        while changed:
            changed = False
            for p in self.phases.values():
                if p.name not in out and set(p.after) & out:
                    out.add(p.name)
                    changed = True
        return out


def graph_path(graph: str) -> Path:
    p = Path(graph)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return conf_dir() / "recipe" / f"{graph}.yaml"


def load_graph(graph: str) -> Graph:
    """Read and check an ablation graph (a name under recipes/ or a YAML path)."""
    path = graph_path(graph)
    if not path.is_file():
        raise ConfigError(f"graph={graph}: {path} is missing")
    raw = read_yaml(path, "ablation graph", ConfigError)
    if not isinstance(raw.get("phases"), dict) or not raw["phases"]:
        raise ConfigError(f"{path}: 'phases' must map phase names to {{recipe, after}}")
    phases = {}
    for name, spec in raw["phases"].items():
        spec = spec or {}
        unknown = sorted(set(spec) - {"recipe", "after", "overrides"})
        if unknown:
            raise ConfigError(f"{path}: phases.{name}: unknown keys {unknown} "
                              f"(known: recipe, after, overrides)")
        phases[str(name)] = Phase(str(name), str(spec.get("recipe", name)),
                                  [str(a) for a in spec.get("after") or []],
                                  [str(o) for o in spec.get("overrides") or []])
    for p in phases.values():
        missing = [a for a in p.after if a not in phases]
        if missing:
            raise ConfigError(f"{path}: phases.{p.name}.after names unknown phases {missing}")
        recipe = conf_dir() / "recipe" / f"{p.recipe}.yaml"
        if not recipe.is_file():
            raise ConfigError(f"{path}: phases.{p.name}: recipe {p.recipe!r} not found "
                              f"({recipe})")
    g = Graph(phases, [str(r) for r in raw.get("eval_roles") or []],
              str(raw.get("eval_split", "val")), bool(raw.get("teacher", True)),
              dict(raw.get("report") or {}), path)
    g.order()
    return g


# --------------------------------------------------------------------------- configs


def user_overrides(overrides: list[str]) -> list[str]:
    """The command line's overrides minus those of ``distill ablate`` itself."""
    return [o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in ABLATE_KEYS]


def phase_config(phase: Phase, base: list[str], experiment: str) -> DictConfig:
    cfg = compose("train", [*base, f"recipe={phase.recipe}", *phase.overrides,
                            f"experiment={experiment}", f"phase={phase.name}"])
    if cfg.get("init_from") and not Path(str(cfg.init_from)).suffix == ".pt" \
            and str(cfg.init_from) not in phase.after:
        raise ConfigError(f"phases.{phase.name}: recipe {phase.recipe} starts from "
                          f"{cfg.init_from!r}; list it in phases.{phase.name}.after")
    return cfg


def _neutral(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config without :data:`NEUTRAL_KEYS`."""
    c = OmegaConf.to_container(cfg, resolve=True)
    for key in NEUTRAL_KEYS:
        *parents, leaf = key.split(".")
        node: Any = c
        for k in parents:
            node = node.get(k, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(leaf, None)
    return c


def fingerprint(cfg: DictConfig, deps: list[str], eval_roles: list[str] | None = None) -> str:
    """The phase's identity: its resolved config without :data:`NEUTRAL_KEYS`, with only the
    data roles it trains or is evaluated on and only the scale budget it trains with
    (pointing an unrelated role at data, or changing another phase's budget, changes
    nothing), and its dependencies' fingerprints."""
    config = _neutral(cfg)
    used = set(cfg.get("train_roles") or []) | set(eval_roles or [])
    if isinstance(config.get("roles"), dict):
        config["roles"] = {k: v for k, v in config["roles"].items() if k in used}
    budgets = config.get("scale", {}).get("budgets")
    if isinstance(budgets, dict):
        config["scale"]["budgets"] = {k: v for k, v in budgets.items() if k == cfg.get("budget")}
    text = json.dumps({"config": config, "deps": deps}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def changed_keys(old_yaml: Path, cfg: DictConfig, limit: int = 4) -> list[str]:
    """Dotted keys whose value differs from the config a phase was trained with."""
    if not old_yaml.is_file():
        return []
    old = _flat(yaml.safe_load(old_yaml.read_text()) or {})
    new = _flat(_neutral(cfg))
    keys = sorted(k for k in set(old) | set(new)
                  if old.get(k) != new.get(k) and not any(k.startswith(n) for n in NEUTRAL_KEYS))
    return keys[:limit] + (["..."] if len(keys) > limit else [])


# --------------------------------------------------------------------------- plan


@dataclass
class Step:
    phase: Phase
    cfg: DictConfig
    fingerprint: str
    action: str        # skip | resume | run | rerun | keep (not selected)
    reason: str = ""
    current: bool = True   # finished with this fingerprint (what a "keep" phase must be)
    status: str = ""       # phase.json's status when the plan was made
    old_scale: str | None = None   # a rerun replacing a finished phase of another scale

    @property
    def run_dir(self) -> Path:
        return Path(str(self.cfg.run_dir))


def _status(run_dir: Path) -> dict[str, Any]:
    f = run_dir / "phase.json"
    if not f.is_file():
        return {}
    try:
        return json.loads(f.read_text())
    except json.JSONDecodeError:
        return {}  # a phase killed while writing it: treated as never started


def plan(graph: Graph, base: list[str], experiment: str, only: list[str] | None = None,
         from_phase: str | None = None) -> list[Step]:
    order = graph.order()
    for name in (only or []) + ([from_phase] if from_phase else []):
        if name not in graph.phases:
            raise ConfigError(f"no phase {name!r} in {graph.path}; phases: {order}")
    selected = set(order)
    if only:
        selected = set(only)
    if from_phase:
        selected &= set(order[order.index(from_phase):])
    fps: dict[str, str] = {}
    steps = []
    for name in order:
        ph = graph.phases[name]
        cfg = phase_config(ph, base, experiment)
        fp = fingerprint(cfg, [fps[d] for d in ph.after], graph.eval_roles)
        fps[name] = fp
        st = _status(Path(str(cfg.run_dir)))
        if st.get("fingerprint") == fp:
            action = "skip" if st.get("status") == "done" else "resume"
            reason = "finished, config unchanged" if action == "skip" else \
                f"interrupted ({st.get('status')})"
        elif st:
            changed = changed_keys(Path(str(cfg.run_dir)) / "config.yaml", cfg)
            action, reason = "rerun", ("changed: " + ", ".join(changed)) if changed else \
                "an upstream phase changed"
        elif Path(str(cfg.run_dir)).exists():
            action, reason = "rerun", "a folder without phase.json is there"
        else:
            action, reason = "run", ""
        current = action == "skip"
        if name not in selected:
            action, reason = "keep", "not selected" + ("" if current else f" (would {action})")
        status = str(st.get("status", "")) if action in ("resume", "skip", "keep") else ""
        old_scale = None
        if action == "rerun" and st.get("status") in ("trained", "done"):
            old = _trained_scale(Path(str(cfg.run_dir)))
            old_scale = old if old and old != str(cfg.scale.name) else None
            if old_scale:
                reason = f"scale {old_scale} -> {cfg.scale.name}"
        steps.append(Step(ph, cfg, fp, action, reason, current, status, old_scale))
    by_name = {s.phase.name: s for s in steps}
    for s in steps:
        if s.action in ("keep", "skip"):
            continue
        for dep in s.phase.after:
            if by_name[dep].action == "keep" and not by_name[dep].current:
                raise ConfigError(f"{s.phase.name} needs {dep}, which is not finished with its "
                                  f"current config; include it (drop --only/--from)")
    return steps


def _trained_scale(run_dir: Path) -> str | None:
    """The scale a phase was trained at (its config.yaml), or None when unknown."""
    f = run_dir / "config.yaml"
    if not f.is_file():
        return None
    try:
        return str(((yaml.safe_load(f.read_text()) or {}).get("scale") or {}).get("name"))
    except yaml.YAMLError:
        return None


def scale_guard(steps: list[Step], scale: str, overwrite: bool, dry_run: bool) -> str | None:
    """Finished phases of another scale are not replaced by accident (a smoke run followed
    by a bare ``distill ablate`` would start the paper's days of training): the real run
    refuses without ``overwrite=true``; a dry run returns the warning to print loudly."""
    other = [s for s in steps if s.old_scale is not None]
    if not other or overwrite:
        return None
    scales = sorted({s.old_scale for s in other})
    msg = (f"the finished phases {[s.phase.name for s in other]} were trained at scale "
           f"{', '.join(scales)}, and this plan replaces them at scale {scale}; pass "
           f"scale={scales[0]} to continue with the finished runs, or overwrite=true to "
           f"replace them (they move to .replaced/)")
    if not dry_run:
        raise ConfigError(msg)
    return msg


def format_plan(steps: list[Step]) -> str:
    lines = [f"{'phase':<13}{'action':<8}{'recipe':<13}{'after':<16}why"]
    for s in steps:
        lines.append(f"{s.phase.name:<13}{s.action:<8}{s.phase.recipe:<13}"
                     f"{','.join(s.phase.after) or '-':<16}{s.reason}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- running


def _write_status(run_dir: Path, step: Step, status: str, **extra: Any) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / ".phase.json.tmp"
    tmp.write_text(json.dumps({"phase": step.phase.name, "recipe": step.phase.recipe,
                               "fingerprint": step.fingerprint, "status": status,
                               "after": step.phase.after, "time": time.time(), **extra},
                              indent=2))
    tmp.replace(run_dir / "phase.json")


def _replace_old(run_dir: Path, experiment_dir: Path) -> Path | None:
    if not run_dir.exists():
        return None
    dest_root = experiment_dir / ".replaced"
    dest_root.mkdir(parents=True, exist_ok=True)
    n = 0
    while (dest_root / f"{run_dir.name}-{n}").exists():
        n += 1
    dest = dest_root / f"{run_dir.name}-{n}"
    shutil.move(str(run_dir), str(dest))
    return dest


def phase_checkpoint(run_dir: Path) -> Path:
    from distill.models import checkpoint as ckpt  # torch: only when evaluating

    found = ckpt.phase_checkpoint(run_dir)
    if found is None:
        raise ConfigError(f"{run_dir}: no best.pt or last.pt to evaluate")
    return found


def evaluate_phase(step: Step, graph: Graph, progress: bool) -> dict[str, Any]:
    """Evaluate the phase's checkpoint on every eval role; returns {role: metrics}."""
    from distill.eval.predictors import CheckpointPredictor

    predictor = CheckpointPredictor(phase_checkpoint(step.run_dir))
    return evaluate_roles(predictor, step.cfg, graph, step.run_dir / "eval", progress)


def evaluate_roles(predictor: Any, cfg: DictConfig, graph: Graph, out_root: Path,
                   progress: bool) -> dict[str, Any]:
    from distill.data.hybrid import HybridConfig
    from distill.data.roles import role_paths
    from distill.eval.evaluate import EvalConfig, eval_dataset, evaluate, write_outputs

    ecfg = EvalConfig(bands=[list(graph.report.get("near_range", {}).get("band", [0.3, 1.0]))],
                      max_frames=OmegaConf.select(cfg, "scale.eval_max_frames"))
    hyb = HybridConfig(**OmegaConf.to_container(cfg.dataset.hybrid, resolve=True))
    results = {}
    data_cfg = OmegaConf.to_container(cfg.dataset, resolve=True)
    for role in graph.eval_roles:
        paths = role_paths(cfg, role, render=True, progress=progress)
        dcfg = {**data_cfg, "path": paths[0] if len(paths) == 1 else None,
                "mix": [] if len(paths) == 1 else [{"path": p} for p in paths]}
        ds, _ = eval_dataset(dcfg, graph.eval_split, predictor.input_size)
        res = evaluate(predictor, ds, ecfg, hyb, progress=False)
        res = {"source": predictor.describe(), "data": {"role": role, "paths": paths,
                                                        "split": graph.eval_split}, **res}
        write_outputs(res, out_root / role, f"{predictor.name} on role {role}")
        results[role] = res
    return results


def _teacher(graph: Graph, steps: list[Step], experiment_dir: Path, progress: bool) -> None:
    """The teacher's row: evaluated once per data configuration."""
    from distill.eval.predictors import TeacherPredictor

    cfg = steps[0].cfg
    key = hashlib.sha256(json.dumps(
        {"roles": OmegaConf.to_container(cfg.roles, resolve=True),
         "synthetic": OmegaConf.to_container(cfg.get("synthetic"), resolve=True),
         "hybrid": OmegaConf.to_container(cfg.dataset.hybrid, resolve=True),
         "size": OmegaConf.to_container(cfg.dataset.size, resolve=True),
         "eval": [graph.eval_roles, graph.eval_split]},
        sort_keys=True, default=str).encode()).hexdigest()[:16]
    out = experiment_dir / "teacher"
    marker = out / "teacher.json"
    if marker.is_file() and json.loads(marker.read_text()).get("fingerprint") == key:
        return
    if out.exists():
        shutil.rmtree(out)

    class Sized(TeacherPredictor):  # the teacher is measured at the students' size
        input_size = tuple(cfg.dataset.size)

    evaluate_roles(Sized(), cfg, graph, out / "eval", progress)
    marker.write_text(json.dumps({"fingerprint": key}))


def run_plan(graph: Graph, steps: list[Step], experiment_dir: Path, progress: bool = True
             ) -> None:
    """Train and evaluate what the plan says. Under ``torchrun`` every rank trains each
    phase (DDP); rank 0 alone moves folders, writes phase.json and evaluates (the next
    phase's process-group set-up waits for it)."""
    from distill.train.trainer import train

    main_rank = int(os.environ.get("RANK", "0")) == 0
    for s in steps:
        if s.action in ("skip", "keep"):
            continue
        if main_rank:
            log.info(f"== {s.phase.name} ({s.action}{': ' + s.reason if s.reason else ''})")
        if s.action == "rerun" and main_rank:
            moved = _replace_old(s.run_dir, experiment_dir)
            log.info(f"   the earlier {s.phase.name} moved to {moved}")
        if s.status != "trained":
            if main_rank:
                _write_status(s.run_dir, s, "running")
            result = train(OmegaConf.merge(s.cfg, {"resume": "auto"}))
            if main_rank:
                _write_status(s.run_dir, s, "trained", steps=result["steps"])
        if main_rank:
            evaluate_phase(s, graph, progress)
            _write_status(s.run_dir, s, "done")
    if graph.teacher and main_rank:
        _teacher(graph, steps, experiment_dir, progress)


def run(cfg: DictConfig, overrides: list[str]) -> int:
    """``distill ablate``: plan, run what is needed, write the report."""
    from distill.eval.report import write_report

    graph = load_graph(str(cfg.graph))
    only = [str(o) for o in cfg.only] if cfg.get("only") else None
    if isinstance(cfg.get("only"), str):
        only = [p for p in str(cfg.only).split(",") if p]
    base = user_overrides(overrides)
    experiment = str(cfg.experiment)
    steps = plan(graph, base, experiment, only, cfg.get("from_phase"))
    experiment_dir = Path(str(cfg.runs_root)) / experiment
    warning = scale_guard(steps, str(cfg.scale.name), bool(cfg.get("overwrite")),
                          bool(cfg.get("dry_run")))
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"ablation {graph.path} -> {experiment_dir} (scale {cfg.scale.name})")
        print(format_plan(steps))
        if warning:
            log.warning(f"SCALE DIFFERS: {warning}")
    if cfg.get("dry_run"):
        return 0
    run_plan(graph, steps, experiment_dir, bool(cfg.trainer.progress))
    if int(os.environ.get("RANK", "0")) != 0:
        return 0
    report = write_report(graph, steps, experiment_dir)
    print(f"\nreport: {report}")
    return 0
