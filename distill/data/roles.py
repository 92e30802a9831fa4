"""Named data roles: what a recipe trains and is evaluated on, without hard-wired paths.

The paper's data sets become roles (``roles`` in ``conf/train.yaml``):

=========  ===========================  ==========================================
role       the paper                    synthetic default
=========  ===========================  ==========================================
general    NYU Depth V2                 rooms
pretrain   SUN RGB-D / DIODE            a broad mix: rooms, lobby, corridor
corridor   the Femto Bolt recording     corridor + glass_corridor
dynamic    LILocBench dynamics_0        lobby (pedestrians)
=========  ===========================  ==========================================

A role is a frame store given by ``path`` (real data: ``roles.general.path=data/nyu``), or,
when ``path`` is null, the synthetic stores of its ``scenes``, rendered on first use into
``<data_root>/synthetic/<scene>-<hash>`` and reused afterwards (the hash covers every
setting that changes the frames, so a changed scale renders a new store and never mixes
with an old one; an interrupted render is rendered again).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf

from distill.config import ConfigError, check_option

ROLE_KEYS = {"path", "scenes", "seed", "frames", "sequence_length"}


def _section(cfg: Any) -> dict[str, Any]:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return dict(cfg or {})


def role_spec(cfg: Any, role: str) -> dict[str, Any]:
    """The role's config section, checked."""
    roles = _section(cfg.get("roles"))
    if role not in roles:
        raise ConfigError(f"roles.{role}: no such data role; known roles: {sorted(roles)}")
    spec = dict(roles[role] or {})
    unknown = sorted(set(spec) - ROLE_KEYS)
    if unknown:
        raise ConfigError(f"roles.{role}: unknown keys {unknown}; known keys {sorted(ROLE_KEYS)}")
    if not spec.get("path") and not spec.get("scenes"):
        raise ConfigError(f"roles.{role}: give path (a frame store) or scenes (synthetic)")
    if not spec.get("path"):
        for scene in spec["scenes"]:
            check_option("scene", str(scene), f"roles.{role}.scenes")
    return spec


def _synth_job(cfg: Any, role: str, spec: dict[str, Any], scene: str, k: int):
    from distill.config import compose
    from distill.data.synthetic.generate import job_from_config, job_hash

    synth = _section(cfg.get("synthetic"))
    frames = int(spec.get("frames") or synth.get("frames", 300))
    seq_len = int(spec.get("sequence_length") or synth.get("sequence_length", 300))
    overrides = [f"scene={scene}", "out=__role__", f"frames={frames}",
                 f"sequence_length={seq_len}",
                 f"seed={int(spec.get('seed', 0)) + 1000 * k}",
                 f"workers={int(synth.get('workers', 2))}"]
    size = synth.get("size")
    if size is not None:
        overrides += [f"rig.height={int(size[0])}", f"rig.width={int(size[1])}"]
    job = job_from_config(compose("synth", overrides))
    root = Path(str(cfg.get("data_root", "data"))) / "synthetic"
    job.out = root / f"{scene}-{job_hash(job)[:10]}"
    return job


def role_paths(cfg: Any, role: str, render: bool = True, progress: bool = True) -> list[str]:
    """Frame store folders of ``role``; synthetic ones are rendered first when needed
    (``render=False``: only the paths, e.g. on ranks other than 0 or in a dry run)."""
    spec = role_spec(cfg, role)
    if spec.get("path"):
        path = Path(str(spec["path"]))
        if render and not (path / "dataset.yaml").is_file():
            raise ConfigError(f"roles.{role}.path={path}: not a frame store (no dataset.yaml)")
        return [str(path)]
    paths = []
    for k, scene in enumerate(spec["scenes"]):
        job = _synth_job(cfg, role, spec, str(scene), k)
        if render:
            _ensure(job, progress)
        paths.append(str(job.out))
    return paths


def _ensure(job: Any, progress: bool) -> None:
    """Render ``job`` unless a complete store of exactly this config is there."""
    from distill.data.synthetic.generate import generate, job_hash

    meta = job.out / "dataset.yaml"
    if meta.is_file():
        old = (yaml.safe_load(meta.read_text()) or {}).get("extra", {}).get("config_hash")
        complete = (job.out / "stats.json").is_file()
        # the folder is named by the hash: anything else there is an interrupted render
        job.overwrite = not (old == job_hash(job) and complete)
    generate(job, progress=progress)


def roles_dataset(cfg: Any, roles: list[str], render: bool = True,
                  progress: bool = True) -> dict[str, Any]:
    """``dataset`` overrides (``path`` or ``mix``) training on ``roles`` together: every role
    gets the same share, split evenly over its stores."""
    if not roles:
        raise ConfigError("train_roles: give at least one data role")
    mix = []
    for role in roles:
        paths = role_paths(cfg, role, render, progress)
        mix += [{"path": p, "weight": 1.0 / len(paths)} for p in paths]
    if len(mix) == 1:
        return {"path": mix[0]["path"], "mix": []}
    return {"path": None, "mix": mix}
