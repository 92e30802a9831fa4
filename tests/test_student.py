"""Student network: configs, shapes, stride selection, parameter count, trace/ONNX parity,
optimizer groups, encoder freezing and local pretrained weights."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import pytest
import timm
import torch

from distill.config import ConfigError, compose
from distill.core.errors import InputError
from distill.models import (
    PretrainedMismatchWarning,
    StudentConfig,
    StudentOutput,
    build_student,
    feature_indices,
    freeze_encoder,
    list_decoders,
    param_groups,
    parameter_counts,
)

EXPORT_WARNINGS = [
    "ignore::FutureWarning", "ignore::DeprecationWarning", "ignore::UserWarning",
    "ignore::torch.jit.TracerWarning",
]


def model_section(name: str, *overrides: str):
    return compose(f"model/{name}", list(overrides)).model


@pytest.fixture(scope="module")
def evit():
    torch.manual_seed(0)
    return build_student(model_section("efficientvit_b1")).eval()


@pytest.fixture(scope="module")
def mnv3():
    torch.manual_seed(0)
    return build_student(model_section("mobilenetv3_small")).eval()


MODEL_FILES = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "conf" /
                                       "model").glob("*.yaml"))


@pytest.mark.parametrize("decoder", list_decoders())
@pytest.mark.parametrize("name", MODEL_FILES)
def test_output_types_and_shapes(name, decoder):
    """Every model file of conf/model with every registered decoder family."""
    torch.manual_seed(0)
    model = build_student(model_section(name, f"model.decoder={decoder}")).eval()
    for h, w in [(32, 48), (40, 56)]:  # 40x56: not a multiple of 32
        with torch.no_grad():
            out = model(torch.randn(2, 3, h, w))
        assert isinstance(out, StudentOutput)
        assert out.depth.shape == (2, 1, h, w) and out.depth.dtype == torch.float32
        assert out.seg_logits.shape == (2, 6, h, w)
        assert out.depth.min() >= 0 and torch.isfinite(out.seg_logits).all()


def test_features_are_chosen_by_stride(mnv3, evit):
    # timm: mobilenetv3_small_100 features at reductions [2, 4, 8, 16, 32] -> skip index 0
    assert feature_indices("mobilenetv3_small_100") == (1, 2, 3, 4)
    assert feature_indices("efficientvit_b1") == (0, 1, 2, 3)
    for model in (mnv3, evit):
        assert model.encoder.feature_info.reduction() == [4, 8, 16, 32]
        with torch.no_grad():
            feats = model.encoder(torch.randn(1, 3, 64, 96))
        assert [tuple(f.shape[-2:]) for f in feats] == [(16, 24), (8, 12), (4, 6), (2, 3)]
        assert [f.shape[1] for f in feats] == list(model.encoder_channels)
    assert evit.encoder_channels == (32, 64, 128, 256)
    with pytest.raises(ConfigError, match=r"strides \[16, 32, 64\]"):
        build_student(StudentConfig(backbone="efficientvit_m0"))


def test_efficientvit_b1_parameter_count(evit):
    counts = parameter_counts(evit)
    print(f"\nefficientvit_b1 student parameters: {counts}")
    # one decoder with widths (80, 56, 32) over encoder widths (32, 64, 128, 256), by hand:
    # each stage = ConvT(k2) + BN + 3x3 fuse conv over [up, skip] + BN
    stage16 = 256 * 80 * 4 + 2 * 80 + (80 + 128) * 80 * 9 + 2 * 80
    stage8 = 80 * 56 * 4 + 2 * 56 + (56 + 64) * 56 * 9 + 2 * 56
    stage4 = 56 * 32 * 4 + 2 * 32 + (32 + 32) * 32 * 9 + 2 * 32
    heads = (32 * 9 + 1) + (32 * 6 * 9 + 6)
    assert counts["decoders"] == 2 * (stage16 + stage8 + stage4) + heads == 674_727
    assert abs(counts["encoder"] - 4_643_936) < 0.01 * 4_643_936  # timm's four stages
    assert 5.25e6 <= counts["total"] <= 5.40e6  # docs/student.md: 5.32 M (paper: 5.31 M)


def test_every_parameter_gets_a_gradient(mnv3):
    model = build_student(StudentConfig(backbone="mobilenetv3_small_100")).train()
    out = model(torch.randn(2, 3, 32, 48))
    (out.depth.mean() + out.seg_logits.square().mean()).backward()
    unused = [n for n, p in model.named_parameters() if p.grad is None]
    assert unused == []


def test_channels_last_matches_contiguous(evit):
    x = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        ref = evit(x)
        cl_model = build_student(StudentConfig()).eval()
        cl_model.load_state_dict(evit.state_dict())
        cl_model = cl_model.to(memory_format=torch.channels_last)
        out = cl_model(x.contiguous(memory_format=torch.channels_last))
    torch.testing.assert_close(out.depth, ref.depth, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.seg_logits, ref.seg_logits, atol=1e-5, rtol=1e-5)


@pytest.mark.filterwarnings(*EXPORT_WARNINGS)
def test_jit_trace_serves_other_input_sizes(evit):
    traced = torch.jit.trace(evit, torch.randn(1, 3, 32, 48))
    for shape in [(1, 3, 32, 48), (2, 3, 64, 96), (1, 3, 40, 56)]:
        x = torch.randn(shape)
        with torch.no_grad():
            ref = evit(x)
            depth, seg = traced(x)
        assert depth.shape == (shape[0], 1, *shape[2:])
        torch.testing.assert_close(depth, ref.depth, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(seg, ref.seg_logits, atol=1e-5, rtol=1e-5)


@pytest.mark.filterwarnings(*EXPORT_WARNINGS)
def test_onnx_export_runs_in_onnxruntime(evit):
    ort = pytest.importorskip("onnxruntime")
    buf = io.BytesIO()
    torch.onnx.export(evit, (torch.randn(1, 3, 32, 48),), buf, dynamo=False, opset_version=17,
                      input_names=["image"], output_names=list(StudentOutput._fields),
                      dynamic_axes={"image": {0: "batch", 2: "height", 3: "width"}})
    session = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])
    assert [o.name for o in session.get_outputs()] == ["depth", "seg_logits"]
    for shape in [(1, 3, 32, 48), (2, 3, 64, 96)]:
        x = torch.randn(shape)
        with torch.no_grad():
            ref = evit(x)
        depth, seg = session.run(None, {"image": x.numpy()})
        assert depth.shape == (shape[0], 1, *shape[2:]) and seg.shape == (shape[0], 6, *shape[2:])
        np.testing.assert_allclose(depth, ref.depth.numpy(), atol=1e-4, rtol=0)
        np.testing.assert_allclose(seg, ref.seg_logits.numpy(), atol=1e-4, rtol=0)


def test_param_groups_cover_every_parameter_once(mnv3):
    groups = param_groups(mnv3, lr=1e-3, encoder_lr_mult=0.1, weight_decay=1e-4)
    assert [g["name"] for g in groups] == ["encoder.decay", "encoder.no_decay",
                                           "decoder.decay", "decoder.no_decay"]
    seen = [id(p) for g in groups for p in g["params"]]
    assert len(seen) == len(set(seen)) == len(list(mnv3.parameters()))
    encoder_ids = {id(p) for p in mnv3.encoder.parameters()}
    names = {id(p): n for n, p in mnv3.named_parameters()}
    for g in groups:
        in_encoder = g["name"].startswith("encoder")
        assert g["lr"] == pytest.approx(1e-4 if in_encoder else 1e-3)
        assert g["weight_decay"] == (1e-4 if g["name"].endswith(".decay") else 0.0)
        for p in g["params"]:
            assert (id(p) in encoder_ids) == in_encoder
            assert (p.ndim > 1) == g["name"].endswith(".decay"), names[id(p)]
    no_decay = {names[id(p)] for g in groups if g["weight_decay"] == 0 for p in g["params"]}
    assert "depth_head.bias" in no_decay and "seg_decoder.up4.up.1.weight" in no_decay  # BN
    opt = torch.optim.AdamW(groups)
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([1e-4, 1e-4, 1e-3, 1e-3])
    with pytest.raises(ValueError, match="lr > 0"):
        param_groups(mnv3, lr=0.0)


def test_freeze_encoder_stops_grads_and_norm_statistics():
    model = build_student(StudentConfig(backbone="mobilenetv3_small_100"))
    freeze_encoder(model, True)
    model.train()
    assert model.training and not model.encoder.training and model.depth_decoder.training
    stats = {k: v.clone() for k, v in model.encoder.state_dict().items() if "running" in k}
    out = model(torch.randn(2, 3, 32, 48))
    (out.depth.mean() + out.seg_logits.mean()).backward()
    assert all(p.grad is None for p in model.encoder.parameters())
    assert all(p.grad is not None for n, p in model.named_parameters()
               if not n.startswith("encoder."))
    for k, v in model.encoder.state_dict().items():
        if k in stats:
            assert torch.equal(v, stats[k]), k
    freeze_encoder(model, False)
    assert model.encoder.training and all(p.requires_grad for p in model.parameters())
    out = model(torch.randn(2, 3, 32, 48))
    out.depth.mean().backward()
    assert all(p.grad is not None for p in model.encoder.parameters())


def _encoders_equal(a, b) -> bool:
    sa, sb = a.encoder.state_dict(), b.encoder.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_local_pretrained_state_dict_loads(tmp_path, mnv3):
    path = tmp_path / "backbone.pth"
    torch.save(mnv3.encoder.state_dict(), path)
    torch.manual_seed(1)
    loaded = build_student(model_section("mobilenetv3_small", f"model.pretrained={path}"))
    assert _encoders_equal(loaded, mnv3)
    report = loaded.pretrained_report
    assert report.loaded == len(mnv3.encoder.state_dict()) and not report.missing
    assert not report.unexpected
    # a trainer checkpoint holding a whole student: its encoder part, decoders skipped
    ckpt = tmp_path / "ckpt.pt"
    torch.save({"model": mnv3.state_dict(), "epoch": 3}, ckpt)
    loaded = build_student(StudentConfig(backbone="mobilenetv3_small_100", pretrained=str(ckpt)))
    assert _encoders_equal(loaded, mnv3)
    assert loaded.pretrained_report.skipped == len(mnv3.state_dict()) - report.loaded
    assert not torch.equal(loaded.depth_head.weight, mnv3.depth_head.weight)


def test_timm_classifier_state_dict_loads_into_features_backbone(tmp_path):
    torch.manual_seed(2)
    classifier = timm.create_model("efficientvit_b1", pretrained=False)
    path = tmp_path / "efficientvit_b1.pth"
    torch.save(classifier.state_dict(), path)  # keys 'stages.0...', backbone has 'stages_0...'
    with pytest.warns(PretrainedMismatchWarning, match="unexpected"):
        model = build_student(StudentConfig(pretrained=str(path)))
    report = model.pretrained_report
    assert report.loaded == len(model.encoder.state_dict()) and report.missing == []
    assert report.unexpected and all(k.startswith("head.") for k in report.unexpected)
    source = {k.replace("_", "."): v for k, v in classifier.state_dict().items()}
    for key, value in model.encoder.state_dict().items():
        assert torch.equal(value, source[key.replace("_", ".")]), key


def test_mismatched_and_invalid_pretrained_files(tmp_path, mnv3):
    state = dict(mnv3.encoder.state_dict())
    dropped = sorted(k for k in state if k.endswith("weight"))[:2]
    for k in dropped:
        del state[k]
    state["extra.weight"] = torch.zeros(3)
    path = tmp_path / "partial.pth"
    torch.save(state, path)
    with pytest.warns(PretrainedMismatchWarning, match=r"missing 2 .*unexpected 1"):
        model = build_student(StudentConfig(backbone="mobilenetv3_small_100",
                                            pretrained=str(path)))
    assert model.pretrained_report.missing == dropped
    assert model.pretrained_report.unexpected == ["extra.weight"]

    text = tmp_path / "notes.txt"
    text.write_text("not a checkpoint\n")
    with pytest.raises(ValueError, match="notes.txt: not a PyTorch state dict"):
        build_student(StudentConfig(backbone="mobilenetv3_small_100", pretrained=str(text)))
    other = tmp_path / "list.pt"
    torch.save({"epoch": 1, "weights": [torch.zeros(1)]}, other)
    with pytest.raises(ValueError, match="list.pt: expected a state dict"):
        build_student(StudentConfig(backbone="mobilenetv3_small_100", pretrained=str(other)))
    with pytest.raises(InputError, match="missing.pth"):
        build_student(StudentConfig(backbone="mobilenetv3_small_100",
                                    pretrained=str(tmp_path / "missing.pth")))
    # a checkpoint of a different backbone: a clear error, not a silent partial load
    wrong = tmp_path / "evit.pth"
    torch.save(timm.create_model("efficientvit_b0", features_only=True).state_dict(), wrong)
    with pytest.raises(ValueError, match="evit.pth"):
        build_student(StudentConfig(backbone="mobilenetv3_small_100", pretrained=str(wrong)))


def test_max_depth_clamps_output():
    torch.manual_seed(0)
    model = build_student(StudentConfig(backbone="mobilenetv3_small_100", max_depth=0.5,
                                        init_depth=3.0)).eval()
    with torch.no_grad():
        depth = model(torch.randn(1, 3, 32, 48)).depth
    assert depth.min() >= 0 and depth.max() <= 0.5 and (depth == 0.5).float().mean() > 0.5


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="unknown keys"):
        build_student({"backbone": "efficientvit_b1", "decoder_width": 3})
    with pytest.raises(ConfigError, match=r"model.decoder: .*transposed_conv"):
        build_student(StudentConfig(decoder="fancy"))
    assert "transposed_conv" in list_decoders()
    with pytest.raises(ConfigError, match="model.backbone"):
        StudentConfig(backbone="no_such_net")
    with pytest.raises(ConfigError, match="model.decoder_channels"):
        StudentConfig(decoder_channels=[64, 32])
    with pytest.raises(ConfigError, match="model.backbone_kwargs"):
        StudentConfig(backbone_kwargs={"pretrained": True})


def test_autocast_forward_is_finite(evit):
    # timm runs EfficientViT's LiteMLA attention in float32 with autocast disabled; the
    # student keeps that path (bfloat16 autocast elsewhere), so the outputs stay finite
    x = torch.randn(1, 3, 32, 48)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = evit(x)
    ref = evit(x)
    assert torch.isfinite(out.depth).all() and torch.isfinite(out.seg_logits).all()
    assert (out.depth.float() - ref.depth).abs().max() < 0.5


def test_the_uncertainty_head_is_a_third_output_that_exports():
    """model.uncertainty adds log_b (starting at an expected error of 0.1 m) and changes
    nothing else; the traced / ONNX graph has it as a third output."""
    from distill.export.onnx_export import export_onnx
    from distill.models import UncertainStudentOutput

    torch.manual_seed(0)
    plain = build_student(model_section("mobilenetv3_small")).eval()
    torch.manual_seed(0)
    unsure = build_student(model_section("mobilenetv3_small", "model.uncertainty=true")).eval()
    x = torch.randn(1, 3, 32, 48)
    with torch.no_grad():
        a, b = plain(x), unsure(x)
    assert isinstance(b, UncertainStudentOutput) and not hasattr(a, "log_b")
    assert b.log_b.shape == (1, 1, 32, 48)
    assert torch.allclose(b.log_b.exp(), torch.full_like(b.log_b, 0.1), rtol=1e-5)
    assert torch.equal(a.depth, b.depth) and torch.equal(a.seg_logits, b.seg_logits)
    ort = pytest.importorskip("onnxruntime")
    import tempfile
    with tempfile.TemporaryDirectory() as d, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = export_onnx(unsure, (32, 48), f"{d}/m.onnx")
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        assert [o.name for o in session.get_outputs()] == ["depth", "seg_logits", "log_b"]
        depth, _, log_b = session.run(None, {"image": x.numpy()})
    np.testing.assert_allclose(log_b, b.log_b.numpy(), atol=1e-5)
    with pytest.raises(ConfigError, match="uncertainty"):
        build_student(model_section("mobilenetv3_small", "model.uncertainty=maybe"))
