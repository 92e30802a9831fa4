"""`distill export`: ONNX FP32/FP16/INT8 artifacts, parity, manifest, benchmark table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from distill.cli.main import main
from distill.config import compose
from distill.core.normalize import IMAGENET_MEAN, IMAGENET_STD
from distill.export.bundle import export_bundle, failed
from distill.export.fp16 import attention_nodes
from distill.export.parity import ParityThresholds, compare
from distill.export.tensorrt_engine import available, trtexec_command
from distill.models import checkpoint as ckpt
from distill.train.trainer import train

SPREAD = 40.0   # the depth head's weights x this: outputs that vary over the image


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 2-step EfficientViT-B1 student on a tiny synthetic corridor (with a val split),
    whose depth head is then scaled by SPREAD and saved as ``spread.pt``. Two steps leave the
    depth at its 2 m initial bias everywhere (2.0007 +- 0.0012 m), against which no parity
    threshold can fail; scaled, the depth varies by about a metre over a frame, and FP16 or
    INT8 errors show."""
    root = tmp_path_factory.mktemp("export")
    cfg = compose("train", ["scale=smoke", f"runs_root={root}/runs", f"data_root={root}/data",
                            "train_roles=[corridor]", "roles.corridor.scenes=[corridor]",
                            "trainer.max_steps=2", "trainer.progress=false",
                            "experiment=exp", "phase=p"])
    train(cfg)
    folder = root / "runs" / "exp" / "p" / "checkpoints"
    state = ckpt.load(folder / "last.pt")
    state["model"]["depth_head.weight"] = state["model"]["depth_head.weight"] * SPREAD
    ckpt.save(folder / "spread.pt", {k: v for k, v in state.items()
                                     if k not in ("format", "version")})
    return root, folder / "spread.pt"


def test_the_parity_student_has_a_real_output_spread(trained):
    root, path = trained
    from distill.data.framestore import FrameStore
    from distill.data.resize import resize_image

    loaded = ckpt.load_student(path)
    store = FrameStore(next((root / "data").rglob("dataset.yaml")).parent)
    h, w = loaded.input_size
    spreads = []
    for ref in store.frames()[:3]:
        rgb = resize_image(store.read(ref).rgb, (h, w)).astype(np.float32) / 255.0
        x = (rgb - np.asarray(IMAGENET_MEAN, np.float32)) / np.asarray(IMAGENET_STD, np.float32)
        with torch.no_grad():
            d = loaded.student(torch.from_numpy(x.transpose(2, 0, 1)[None].copy())).depth
        spreads.append(float(d.max() - d.min()))
    assert min(spreads) > 0.3, spreads


def _export_cfg(root, ckpt, *extra):
    return compose("export", [f"checkpoint={ckpt}", f"out={root}/bundle", "parity_frames=3",
                              "int8.calibration_frames=4", *extra])


def test_bundle_artifacts_pass_parity_and_the_manifest_describes_them(trained):
    root, ckpt = trained
    manifest = export_bundle(_export_cfg(root, ckpt))
    out = root / "bundle"
    assert failed(manifest) == []
    arts = manifest["artifacts"]
    assert set(arts) == {"model.onnx", "model.fp16.onnx", "model.int8.onnx", "model.engine"}
    for name in ("model.onnx", "model.fp16.onnx", "model.int8.onnx"):
        assert (out / name).is_file() and arts[name]["parity"]["passed"], name
        assert arts[name]["parity"]["frames"] == manifest["parity_frames"]["frames"] >= 2
        assert arts[name]["size_mb"] > 0
    assert arts["model.onnx"]["parity"]["depth_max_abs_m"] < 1e-4
    # FP16 halves the file and keeps the attention in FP32
    assert arts["model.fp16.onnx"]["size_mb"] < 0.6 * arts["model.onnx"]["size_mb"]
    fp16 = onnx.load(str(out / "model.fp16.onnx"))
    fp32_model = onnx.load(str(out / "model.onnx"))
    kept = attention_nodes(fp32_model)
    assert arts["model.fp16.onnx"]["fp32_nodes"] == len(kept) > 0
    matmuls = [n for n in fp16.graph.node if n.op_type == "MatMul"]
    assert matmuls and all("/context_module/main/" in n.name for n in matmuls)
    types = {vi.name: vi.type.tensor_type.elem_type for vi in fp16.graph.value_info}
    assert all(types.get(n.output[0]) == onnx.TensorProto.FLOAT for n in matmuls)
    convs = [n for n in fp16.graph.node if n.op_type == "Conv"]
    assert any(types.get(n.output[0]) == onnx.TensorProto.FLOAT16 for n in convs)
    assert [o.type.tensor_type.elem_type for o in fp16.graph.output] == [1, 1]  # FP32 out
    # INT8: static QDQ
    int8 = onnx.load(str(out / "model.int8.onnx"))
    assert any(n.op_type == "QuantizeLinear" for n in int8.graph.node)
    # the manifest has what the runtime configures itself from
    m = json.loads((out / "manifest.json").read_text())
    assert m["input"]["size"] == [64, 96] and m["input"]["name"] == "image"
    assert m["outputs"]["depth"]["units"] == "m" and len(m["outputs"]["seg_logits"][
        "classes"]) == 6
    assert m["source"]["sha256"] and m["opset"] == 17 and m["recipe"] == "p"
    ok, _ = available()
    if not ok:
        assert arts["model.engine"]["status"] == "not_built"
        assert "--stronglyTyped" in arts["model.engine"]["trtexec"]
    readme = (out / "README.md").read_text()
    assert "trtexec" in readme and "| `model.int8.onnx` | int8 |" in readme
    # the same checkpoint and settings again: the bundle is reused, not rebuilt ...
    fp32_mtime = (out / "model.onnx").stat().st_mtime_ns
    again = export_bundle(_export_cfg(root, ckpt))
    assert again["created"] == manifest["created"]
    assert (out / "model.onnx").stat().st_mtime_ns == fp32_mtime
    # ... unless an artifact changed on disk, or the settings did
    (out / "model.int8.onnx").write_bytes(b"broken")
    assert export_bundle(_export_cfg(root, ckpt))["artifacts"]["model.int8.onnx"][
        "parity"]["passed"]
    mtime = (out / "model.onnx").stat().st_mtime_ns
    export_bundle(_export_cfg(root, ckpt, "parity_frames=2"))
    assert (out / "model.onnx").stat().st_mtime_ns != mtime


def test_parity_fails_a_deliberately_broken_artifact(trained, tmp_path):
    """The FP16 artifact passes its thresholds; the same artifact with its depth head's
    weights off by 3 % (an export bug, a wrong cast) fails them."""
    import onnxruntime as ort
    from onnx import numpy_helper

    from distill.data.framestore import FrameStore
    from distill.data.resize import resize_image
    from distill.export.parity import ParityThresholds, compare, reference_outputs, run_artifact

    root, path = trained
    out = tmp_path / "b16"
    export_bundle(_export_cfg(root, path, "artifacts=[fp32,fp16]", f"out={out}"))
    loaded = ckpt.load_student(path)
    h, w = loaded.input_size
    store = FrameStore(next((root / "data").rglob("dataset.yaml")).parent)
    mean, std = np.asarray(IMAGENET_MEAN, np.float32), np.asarray(IMAGENET_STD, np.float32)
    images = np.stack([((resize_image(store.read(r).rgb, (h, w)).astype(np.float32) / 255.0
                         - mean) / std).transpose(2, 0, 1) for r in store.frames()[:3]])
    ref = reference_outputs(loaded.student, images)
    t = compose("export", []).parity.fp16
    limits = ParityThresholds(float(t.max_abs_m), float(t.rmse_m), float(t.seg_agreement))
    good = ort.InferenceSession(str(out / "model.fp16.onnx"), providers=["CPUExecutionProvider"])
    assert compare(ref, run_artifact(good, images), limits)["passed"]
    model = onnx.load(str(out / "model.fp16.onnx"))
    # the depth head: the initialiser of the Conv that produces the depth output's input
    head = next(i for i in model.graph.initializer if "depth_head" in i.name
                and i.name.endswith("weight"))
    head.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(head) * np.float16(1.03),
                                          head.name))
    broken = tmp_path / "broken.onnx"
    onnx.save(model, str(broken))
    bad = ort.InferenceSession(str(broken), providers=["CPUExecutionProvider"])
    res = compare(ref, run_artifact(bad, images), limits)
    assert not res["passed"]
    assert res["depth_rmse_m"] > limits.rmse_m or res["depth_max_abs_m"] > limits.max_abs_m


def test_the_bundle_is_measured_by_distill_eval_like_the_checkpoint(trained):
    root, ckpt = trained
    export_bundle(_export_cfg(root, ckpt, "artifacts=[fp32]", f"out={root}/b32"))
    store = compose("train", ["scale=smoke", f"data_root={root}/data",
                              "roles.corridor.scenes=[corridor]"])
    from distill.data.roles import role_paths

    data = role_paths(store, "corridor", render=False)[0]
    for source, out in ((f"checkpoint={ckpt}", "e_ck"), (f"bundle={root}/b32", "e_onnx")):
        assert main(["eval", source, f"data={data}", f"out={root}/{out}",
                     "progress=false"]) == 0
    a = json.loads((root / "e_ck" / "metrics.json").read_text())["depth"]
    b = json.loads((root / "e_onnx" / "metrics.json").read_text())["depth"]
    assert b["rmse"] == pytest.approx(a["rmse"], rel=1e-4)


def test_a_failing_artifact_is_marked_and_the_command_exits_nonzero(trained, capsys):
    root, ckpt = trained
    rc = main(["export", f"checkpoint={ckpt}", f"out={root}/strict", "parity_frames=2",
               "artifacts=[fp32,fp16]", "parity.fp16.max_abs_m=0.0", "parity.fp16.rmse_m=0.0"])
    assert rc == 1
    assert "parity FAILED for ['model.fp16.onnx']" in capsys.readouterr().err   # a log line
    m = json.loads((root / "strict" / "manifest.json").read_text())
    assert m["artifacts"]["model.fp16.onnx"]["parity"]["passed"] is False
    assert m["artifacts"]["model.onnx"]["parity"]["passed"] is True


def test_benchmark_table_has_every_backend(trained, capsys):
    root, ckpt = trained
    rc = main(["export", f"checkpoint={ckpt}", f"out={root}/bench", "parity_frames=2",
               "int8.calibration_frames=2", "benchmark=true", "bench.runs=3",
               "bench.warmup=1", "bench.eval_frames=2"])
    assert rc == 0
    out = capsys.readouterr().out
    for row in ("pytorch eager fp32", "onnxruntime fp32", "onnxruntime fp16",
                "onnxruntime int8"):
        assert row in out
    lat = json.loads((root / "bench" / "manifest.json").read_text())["latency"]
    rows = {r["row"]: r for r in lat["rows"]}
    assert all(r["latency_ms_median"] > 0 and r["peak_rss_mb"] > 10 for r in rows.values())
    assert rows["onnxruntime fp32"]["accuracy"]["rmse"] == pytest.approx(
        rows["pytorch eager fp32"]["accuracy"]["rmse"], rel=1e-3)


def test_parity_compare_and_errors(trained):
    ref = (np.ones((2, 4, 4), np.float32), np.zeros((2, 4, 4), np.int64))
    lim = ParityThresholds(0.1, 0.05, 0.9)
    assert compare(ref, (ref[0] + 0.05, ref[1]), lim)["passed"]
    assert not compare(ref, (ref[0] + 0.2, ref[1]), lim)["passed"]
    nan = ref[0].copy()
    nan[0, 0, 0] = np.nan
    bad = compare(ref, (nan, ref[1]), lim)
    assert not bad["passed"] and bad["finite"] is False
    assert not compare(ref, (ref[0], ref[1] + 1), lim)["passed"]
    assert "--maxShapes=image:4x3x240x320" in trtexec_command("model.fp16.onnx", (240, 320))
    root, _ = trained
    assert main(["export", f"checkpoint={root}/nope.pt"]) == 2
    assert main(["export", f"checkpoint={trained[1]}", "artifacts=[fp64]",
                 f"out={root}/x"]) == 2


def test_int8_scopes_quantize_only_the_named_layers(trained, tmp_path):
    from distill.export.int8 import Int8Config, to_int8
    from distill.export.onnx_export import export_onnx
    from distill.models import StudentConfig, build_student

    src = export_onnx(build_student(StudentConfig()), (64, 96), tmp_path / "m.onnx")
    cal = [np.random.default_rng(i).standard_normal((1, 3, 64, 96)).astype(np.float32)
           for i in range(2)]
    dst, _ = to_int8(src, tmp_path / "q.onnx", cal, Int8Config(op_types=["Conv"],
                                                               scopes=["decoder"]))
    model = onnx.load(str(dst))
    quantized = {n.input[0] for n in model.graph.node if n.op_type == "DequantizeLinear"}
    consumers = [n for n in model.graph.node if n.op_type == "Conv"
                 and any(i in quantized or i.endswith("_DequantizeLinear_Output")
                         for i in n.input)]
    assert consumers and all("decoder" in n.name for n in consumers)


def test_fp16_keeps_a_large_attention_numerator_in_fp32(tmp_path):
    """A trained student's linear-attention numerator reaches 6-7e4, past FP16's 65,504:
    the FP32 -> FP16 -> FP32 round trip the converter leaves between two FP32 nodes turned
    it into inf (NaN depth). The FP16 artifact must read the FP32 tensor directly."""
    from distill.export.fp16 import to_fp16

    class Main(torch.nn.Module):
        def forward(self, q, kv):
            num = q @ kv                               # 9e4: beyond FP16
            return num[..., :-1] / (num[..., -1:] + 1e-3)

    class Context(torch.nn.Module):   # the ONNX scope .../context_module/main/ of LiteMLA
        def __init__(self):
            super().__init__()
            self.main = Main()

        def forward(self, q, kv):
            return self.main(q, kv)

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = torch.nn.Conv2d(1, 1, 1)
            self.context_module = Context()

        def forward(self, x):
            y = self.conv(x)[:, 0]                     # (1, 4, 4), FP16 in the artifact
            q = y * 0 + 300.0
            kv = torch.ones(4, 5) * 75.0
            return self.context_module(q, kv)

    net = Net().eval()
    torch.onnx.export(net, (torch.ones(1, 1, 4, 4),), str(tmp_path / "m.onnx"),
                      input_names=["x"], output_names=["y"], opset_version=17, dynamo=False)
    dst, kept, _ = to_fp16(tmp_path / "m.onnx", tmp_path / "m16.onnx")
    assert any("MatMul" in k for k in kept)
    import onnxruntime as ort

    sess = ort.InferenceSession(str(dst), providers=["CPUExecutionProvider"])
    y = sess.run(None, {"x": np.ones((1, 1, 4, 4), np.float32)})[0]
    assert np.isfinite(y).all() and np.allclose(y, 1.0, atol=1e-3)


def test_an_uncertainty_head_travels_with_the_bundle_to_the_runtime(tmp_path):
    """A student trained with model.uncertainty exports log_b in every ONNX artifact and the
    manifest, and the runtime's ONNX backend hands it to the pipeline."""
    from distill.runtime.backend import build_backend

    cfg = compose("train", ["scale=smoke", f"runs_root={tmp_path}/runs",
                            f"data_root={tmp_path}/data", "train_roles=[corridor]",
                            "roles.corridor.scenes=[corridor]", "trainer.max_steps=2",
                            "trainer.progress=false", "experiment=exp", "phase=u",
                            "model=mobilenetv3_small", "model.uncertainty=true"])
    train(cfg)
    ckpt = tmp_path / "runs" / "exp" / "u" / "checkpoints" / "last.pt"
    manifest = export_bundle(compose("export", [f"checkpoint={ckpt}", f"out={tmp_path}/b",
                                                "parity_frames=2", "artifacts=[fp32,fp16]"]))
    assert failed(manifest) == []
    assert manifest["outputs"]["log_b"]["shape"][1] == 1
    for name in ("model.onnx", "model.fp16.onnx"):
        graph = onnx.load(str(tmp_path / "b" / name)).graph
        assert [o.name for o in graph.output] == ["depth", "seg_logits", "log_b"], name
    inf = build_backend("onnx", str(tmp_path / "b")).infer(np.zeros((64, 96, 3), np.uint8))
    assert inf.log_b is not None and inf.log_b.shape == inf.depth.shape
    assert np.isfinite(inf.log_b).all()


RUNTIME_PYTHON = Path(__file__).resolve().parents[1] / ".venv-runtime" / "bin" / "python"
NO_TRAINING_STACK = r'''
import importlib.abc, json, sys
BLOCKED = ("torch", "torchvision", "timm", "tensorboard", "matplotlib", "hydra", "omegaconf")
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is not installed (runtime-only environment)")
        return None
sys.meta_path.insert(0, Block())
import numpy as np
from distill.runtime.backend import build_backend
from distill.runtime.pipeline import FusionPipeline, LidarSpec, RuntimeFrame, named_config
be = build_backend("onnx", sys.argv[1])
pipe = FusionPipeline(named_config("L+D"), be)
rng = np.random.default_rng(0)
h, w = 48, 64
K = np.array([[40.0, 0, 31.5], [0, 40.0, 23.5], [0, 0, 1]])
T = np.eye(4); T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]; T[2, 3] = 0.35
tof = np.full((h, w), 1.5, np.float32); tof[:, : w // 2] = 0.0     # half the ToF lost
conf = np.where(tof > 0, 0.9, 0.0).astype(np.float32)
scan = np.full(360, 2.0, np.float32)
for i in range(3):
    res = pipe.step(RuntimeFrame(0.1 * i, (0.0, 0.0, 0.0), K, T,
                                 rng.integers(0, 255, (h, w, 3), dtype=np.uint8), tof, conf,
                                 scan, LidarSpec(-np.pi, np.pi / 180, 0.05, 10.0, np.eye(4))))
print(json.dumps({"torch_loaded": any(m.split(".")[0] in BLOCKED for m in sys.modules),
                  "learned": int((res.source == 2).sum()), "costmap": list(res.costmap.shape),
                  "health": res.scale.health, "backend": be.name}))
'''


def test_a_bundle_runs_through_the_runtime_without_the_training_stack(trained, tmp_path):
    """The robot's install: a bundle exported by the full install runs through
    FusionPipeline in a process where torch, timm, tensorboard, matplotlib, Hydra and
    OmegaConf cannot be imported, and, where `make runtime` has built it (CI does), in the
    runtime-only environment itself."""
    import json as _json
    import subprocess
    import sys

    root, ckpt = trained
    out = tmp_path / "robot_bundle"
    export_bundle(_export_cfg(root, ckpt, "artifacts=[fp32]", f"out={out}"))
    pythons = [sys.executable]
    if RUNTIME_PYTHON.exists():       # `make runtime` (CI builds it): the real robot install
        probe = subprocess.run([str(RUNTIME_PYTHON), "-c", "import torch"], capture_output=True)
        assert probe.returncode != 0, "the runtime-only environment has torch"
        pythons.append(str(RUNTIME_PYTHON))
    for py in pythons:
        run = subprocess.run([py, "-c", NO_TRAINING_STACK, str(out)], capture_output=True,
                             text=True, timeout=300)
        assert run.returncode == 0, f"{py}: {run.stderr[-3000:]}"
        got = _json.loads(run.stdout.strip().splitlines()[-1])
        assert got["torch_loaded"] is False and got["backend"] == "onnxruntime"
        assert got["learned"] > 0 and got["costmap"] == [120, 120]
