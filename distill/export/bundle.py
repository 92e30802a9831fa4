"""``distill export``: a checkpoint becomes a deployable bundle folder.

``export/<name>/`` holds ``model.onnx`` (FP32), ``model.fp16.onnx`` (FP16, attention in
FP32), ``model.int8.onnx`` (static QDQ INT8), ``model.engine`` (TensorRT FP16, where TensorRT
and a GPU exist), ``manifest.json`` and ``README.md``. Every artifact is checked against
PyTorch on frames of a frame store (:mod:`distill.export.parity`); a failing artifact is
marked failed in the manifest and the command exits non-zero.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from distill.config import ConfigError, to_dataclass
from distill.core.classes import CLASSES, IGNORE_INDEX
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.data.dataset import FrameDataset
from distill.export import tensorrt_engine
from distill.export.fp16 import to_fp16
from distill.export.int8 import Int8Config, to_int8
from distill.export.onnx_export import INPUT, UNCERTAINTY, export_onnx, output_names
from distill.export.parity import ParityThresholds, compare, reference_outputs, run_artifact
from distill.models.checkpoint import resolve as ckpt_resolve

log = logging.getLogger(__name__)

FORMAT = "bootstrap-distill-export"
VERSION = 1
FILES = {"fp32": "model.onnx", "fp16": "model.fp16.onnx", "int8": "model.int8.onnx",
         "engine": "model.engine"}


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def frame_stores(train_cfg: DictConfig, data: str | None) -> list[str]:
    """Where parity and calibration frames come from: ``data=``, else the checkpoint's own
    training data (its store, mix or data roles)."""
    if data:
        return [str(data)]
    if train_cfg.get("data"):
        return [str(train_cfg.data)]
    ds = train_cfg.get("dataset", {})
    if ds.get("path"):
        return [str(ds.path)]
    if ds.get("mix"):
        return [str(m["path"]) for m in ds.mix]
    if train_cfg.get("train_roles"):
        from distill.data.roles import role_paths

        paths = [p for r in train_cfg.train_roles for p in role_paths(train_cfg, r, False)]
        if all((Path(p) / "dataset.yaml").is_file() for p in paths):
            return paths
    raise ConfigError("data: give a frame store for the parity and calibration frames "
                      "(the checkpoint's training data is not on this machine)")


def load_images(stores: list[str], size: tuple[int, int], n: int, split: str | None,
                offset: int = 0) -> np.ndarray:
    """``n`` ImageNet-normalised images (N, 3, H, W), spread evenly over the stores' frames."""
    parts = []
    for s in stores:
        from distill.data.framestore import FrameStore

        sp = split if split and split in FrameStore(s).meta.splits else None
        parts.append(FrameDataset(Path(s), split=sp, size=size))
    total = sum(len(p) for p in parts)
    if total == 0:
        raise ConfigError(f"{stores}: no frames for parity/calibration")
    picks = np.unique(np.linspace(0, total - 1, min(n, total)).round().astype(int) + offset)
    out = []
    for k in picks % total:
        for p in parts:
            if k < len(p):
                out.append(p[int(k)]["image"].numpy())
                break
            k -= len(p)
    return np.stack(out).astype(np.float32)


def _session(path: Path):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def _limits(cfg: DictConfig, precision: str) -> ParityThresholds:
    return to_dataclass(ParityThresholds, cfg.parity[precision], f"export.parity.{precision}")


def export_bundle(cfg: DictConfig) -> dict[str, Any]:
    """Write the bundle; returns the manifest."""
    from distill.eval.predictors import CheckpointPredictor

    ck_path = ckpt_resolve(str(cfg.checkpoint), str(cfg.runs_root), str(cfg.experiment),
                           "checkpoint")
    pred = CheckpointPredictor(ck_path, weights=str(cfg.weights))
    train_cfg = pred.config
    if pred.input_size is None:
        raise ConfigError(f"{ck_path}: its config has no dataset.size to export at")
    size = tuple(cfg.size) if cfg.get("size") else pred.input_size
    name = str(cfg.name or train_cfg.get("phase") or ck_path.stem)
    out = Path(str(cfg.out)) if cfg.get("out") else Path("export") / name
    if out.exists() and any(out.iterdir()) and not cfg.overwrite:
        if not (out / "manifest.json").is_file():
            raise ConfigError(f"{out}: exists and is not an export bundle (overwrite=true)")
    ck_sha = sha256(ck_path)
    settings = export_settings(cfg)
    if not cfg.overwrite:
        done = _up_to_date(out, ck_sha, settings)
        if done is not None:
            log.info(f"{out}: up to date (same checkpoint and settings; overwrite=true re-exports)")
            return done
    out.mkdir(parents=True, exist_ok=True)
    wanted = [str(a) for a in cfg.artifacts]
    unknown = sorted(set(wanted) - set(FILES))
    if unknown:
        raise ConfigError(f"export.artifacts: unknown {unknown}; choose from {list(FILES)}")
    stores = frame_stores(train_cfg, cfg.get("data"))
    parity_images = load_images(stores, size, int(cfg.parity_frames), cfg.get("split"))
    ref = reference_outputs(pred.student, parity_images)
    artifacts: dict[str, Any] = {}
    log.info(f"exporting {ck_path} ({pred.weights} weights) at {size[0]}x{size[1]} to {out}")

    fp32 = export_onnx(pred.student, size, out / FILES["fp32"], int(cfg.opset),
                       bool(cfg.dynamic_hw))
    artifacts[FILES["fp32"]] = {"precision": "fp32", "parity": compare(
        ref, run_artifact(_session(fp32), parity_images), _limits(cfg, "fp32"))}
    if "fp16" in wanted:
        p, kept, truncated = to_fp16(fp32, out / FILES["fp16"])
        artifacts[FILES["fp16"]] = {"precision": "fp16", "fp32_nodes": len(kept),
                                    "weights_flushed_to_1e-7": truncated,
                                    "fp32_scope": "EfficientViT linear attention (LiteMLA)",
                                    "parity": compare(ref, run_artifact(_session(p),
                                                      parity_images), _limits(cfg, "fp16"))}
    if "int8" in wanted:
        icfg = to_dataclass(Int8Config, cfg.int8, "export.int8")
        cal = load_images(stores, size, icfg.calibration_frames, cfg.get("calibration_split"),
                          offset=1)
        p, info = to_int8(fp32, out / FILES["int8"], [c[None] for c in cal], icfg)
        artifacts[FILES["int8"]] = {"precision": "int8", "int8": {**OmegaConf.to_container(
            cfg.int8, resolve=True), **info}, "parity": compare(
            ref, run_artifact(_session(p), parity_images), _limits(cfg, "int8"))}
    if "engine" in wanted:
        artifacts[FILES["engine"]] = _engine(out, size, cfg, ref, parity_images)
    for fname, art in artifacts.items():
        f = out / fname
        if f.is_file():
            art["size_mb"] = round(f.stat().st_size / 1e6, 3)
            art["sha256"] = sha256(f)
    manifest = {
        "format": FORMAT, "version": VERSION, "name": name,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "input": {"name": INPUT, "size": list(size), "layout": "NCHW", "dtype": "float32",
                  "color": "RGB", "scale": 1 / 255, "mean": list(IMAGENET_MEAN),
                  "std": list(IMAGENET_STD), "dynamic_batch": True,
                  "dynamic_hw": bool(cfg.dynamic_hw)},
        "outputs": {"depth": {"shape": ["batch", 1, *size], "units": "m",
                              "kind": "metric_depth",
                              "max_depth": train_cfg.model.get("max_depth")},
                    "seg_logits": {"shape": ["batch", len(CLASSES), *size],
                                   "classes": list(CLASSES), "ignore_index": IGNORE_INDEX},
                    **({UNCERTAINTY: {"shape": ["batch", 1, *size], "units": "log m",
                                      "meaning": "log of the expected |depth error| (the "
                                                 "Laplace scale b)"}}
                       if UNCERTAINTY in output_names(pred.student) else {})},
        "source": {"checkpoint": str(ck_path), "sha256": ck_sha, "step": pred.step,
                   "weights": pred.weights, "backbone": str(train_cfg.model.backbone),
                   "recipe": train_cfg.get("phase"), "summary": train_cfg.get("summary"),
                   "experiment": train_cfg.get("experiment")},
        "recipe": train_cfg.get("phase"),
        "source_checkpoint": str(ck_path),
        "opset": int(cfg.opset),
        "parity_frames": {"stores": stores, "frames": int(len(parity_images))},
        "artifacts": artifacts,
        "settings": settings,
        "latency": None,
    }
    for fname in set(FILES.values()) - {f for f, a in artifacts.items()
                                         if (out / f).is_file() and "sha256" in a}:
        (out / fname).unlink(missing_ok=True)   # no stale artifact of an earlier export
    _write(out, manifest, size, cfg)
    return manifest


_NOT_SETTINGS = ("checkpoint", "experiment", "runs_root", "name", "out", "overwrite",
                 "benchmark", "bench")


def export_settings(cfg: DictConfig) -> dict[str, Any]:
    """The export options that shape the artifacts (not where they go, not benchmarking)."""
    d = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(d, dict)
    return {k: v for k, v in d.items() if k not in _NOT_SETTINGS}


def _up_to_date(out: Path, ck_sha: str, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The bundle's manifest when it was exported from this checkpoint with these settings,
    every artifact is intact (sha256) and passed its parity check; else None."""
    try:
        m = json.loads((out / "manifest.json").read_text())
    except (OSError, ValueError):
        return None
    if m.get("source", {}).get("sha256") != ck_sha or m.get("settings") != settings:
        return None
    engine = m.get("artifacts", {}).get(FILES["engine"], {})
    if engine.get("status") == "not_built" and tensorrt_engine.available()[0]:
        return None   # TensorRT has appeared since: build the engine now
    for fname, art in m.get("artifacts", {}).items():
        if "sha256" in art and (not (out / fname).is_file() or sha256(out / fname)
                                != art["sha256"]):
            return None
    return None if failed(m) else m


def _engine(out: Path, size: tuple[int, int], cfg: DictConfig, ref, images) -> dict[str, Any]:
    ok, why = tensorrt_engine.available()
    cmd = tensorrt_engine.trtexec_command(FILES["fp16"], size, int(cfg.max_batch))
    if not ok:
        return {"precision": "fp16", "status": "not_built", "reason": why, "trtexec": cmd}
    if not (out / FILES["fp16"]).is_file():
        return {"precision": "fp16", "status": "not_built", "reason": "needs fp16 artifact",
                "trtexec": cmd}
    engine = tensorrt_engine.build_engine(out / FILES["fp16"], out / FILES["engine"], size,
                                          int(cfg.max_batch))
    runner = tensorrt_engine.EngineRunner(engine)
    got = run_artifact(runner, images)
    return {"precision": "fp16", "status": "built", "trtexec": cmd,
            "parity": compare(ref, got, _limits(cfg, "engine"))}


def _write(out: Path, manifest: dict[str, Any], size: tuple[int, int], cfg: DictConfig) -> None:
    tmp = out / ".manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2, default=str))
    tmp.replace(out / "manifest.json")
    template = Path(__file__).with_name("bundle_readme.md").read_text()
    rows = []
    for fname, art in manifest["artifacts"].items():
        p = art.get("parity") or {}
        status = ("passed" if p.get("passed") else "FAILED") if p else art.get("status", "-")
        rows.append(f"| `{fname}` | {art['precision']} | {art.get('size_mb', '-')} | "
                    f"{_f(p.get('depth_max_abs_m'))} | {_f(p.get('depth_rmse_m'))} | "
                    f"{_f(p.get('seg_agreement'))} | {status} |")
    text = template.format(
        name=manifest["name"], h=size[0], w=size[1], checkpoint=manifest["source"]["checkpoint"],
        sha=manifest["source"]["sha256"][:16], recipe=manifest["recipe"],
        table="\n".join(rows),
        trtexec=tensorrt_engine.trtexec_command(FILES["fp16"], size, int(cfg.max_batch)))
    (out / "README.md").write_text(text)


def _f(v: Any) -> str:
    return "-" if v is None else f"{v:.3g}"


def failed(manifest: dict[str, Any]) -> list[str]:
    return [f for f, a in manifest["artifacts"].items()
            if a.get("parity") and not a["parity"]["passed"]]


def run(cfg: DictConfig) -> int:
    manifest = export_bundle(cfg)
    out = Path(str(cfg.out)) if cfg.get("out") else Path("export") / manifest["name"]
    print(f"{'artifact':<18}{'size MB':>9}{'max |d| m':>11}{'rmse m':>10}{'seg agree':>11}  "
          f"parity")
    for fname, art in manifest["artifacts"].items():
        p = art.get("parity") or {}
        status = ("passed" if p.get("passed") else "FAILED") if p else \
            f"{art.get('status')}: {art.get('reason')}"
        print(f"{fname:<18}{art.get('size_mb', '-')!s:>9}{_f(p.get('depth_max_abs_m')):>11}"
              f"{_f(p.get('depth_rmse_m')):>10}{_f(p.get('seg_agreement')):>11}  {status}")
    eng = manifest["artifacts"].get(FILES["engine"])
    if eng and eng.get("status") == "not_built":
        log.info(f"TensorRT engine not built ({eng['reason']}); on the robot: {eng['trtexec']}")
    if cfg.get("benchmark"):
        from distill.export.benchmark import benchmark_bundle

        manifest["latency"] = benchmark_bundle(out, manifest, cfg)
        _write(out, manifest, tuple(manifest["input"]["size"]), cfg)
    bad = failed(manifest)
    print(f"bundle: {out} (manifest.json, README.md)")
    if bad:
        log.error(f"parity FAILED for {bad}: see manifest.json artifacts.<file>.parity")
        return 1
    return 0
