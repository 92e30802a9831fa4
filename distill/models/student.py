"""The compact depth + segmentation student (paper, "Compact Student Training Objective").

A timm backbone built with ``features_only=True`` gives features at strides 4, 8, 16 and
32, chosen by stride from its ``feature_info`` so that backbones with extra strides
(MobileNetV3-Small also has stride 2) work from the config alone. Two lightweight decoders
(:mod:`distill.models.decoder`, picked by name from :mod:`distill.models.registry`) read the
same skip features; a depth head (1 channel, ReLU, metres) and a segmentation head (one logit
per class) predict at stride 4, bilinearly upsampled to the input size.

No weights are fetched from a hub: ``pretrained`` is ``None`` or a local state-dict /
checkpoint file, loaded with ``torch.load(weights_only=True)`` (or safetensors), and the
missing / unexpected keys are reported.

The forward has no Python-side shape logic: it traces with ``torch.jit.trace`` and exports
to ONNX (outputs ``depth``, ``seg_logits``) for any input size.

``uncertainty=True`` adds a third head on the depth decoder: ``log_b``, the log of the
expected absolute depth error in metres (the scale ``b`` of a Laplace distribution), trained
with the heteroscedastic form of the berHu loss (:mod:`distill.losses.objective`) and
exported as a third output for the runtime's gate (``safeguards.uncertainty_ratio``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import timm
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from distill.config import ConfigError, to_dataclass
from distill.core.classes import CLASSES
from distill.core.errors import InputError
from distill.models.registry import get_decoder

FEATURE_STRIDES = (4, 8, 16, 32)
# timm arguments the student sets itself (a backbone_kwargs entry may not override them)
_RESERVED_BACKBONE_KWARGS = ("pretrained", "features_only", "out_indices", "checkpoint_path",
                             "pretrained_cfg", "pretrained_cfg_overlay")
# wrappers whose prefix is stripped from state-dict keys: DDP, torch.compile
_WRAPPER_PREFIXES = ("module.", "_orig_mod.")
# checkpoint entries that may hold the model's state dict, in the order they are tried
_CHECKPOINT_KEYS = ("model", "state_dict", "model_state_dict")


class StudentOutput(NamedTuple):
    """What the student predicts for a (B, 3, H, W) batch. A traced or ONNX model returns
    the same two tensors as a plain tuple / outputs named ``depth`` and ``seg_logits``."""

    depth: Tensor        # (B, 1, H, W) metres, >= 0 (and <= max_depth when set)
    seg_logits: Tensor   # (B, num_classes, H, W) unnormalised class scores


class UncertainStudentOutput(NamedTuple):
    """A student with ``uncertainty=True``: the two outputs and ``log_b`` (a third ONNX
    output of that name)."""

    depth: Tensor        # (B, 1, H, W) metres
    seg_logits: Tensor   # (B, num_classes, H, W)
    log_b: Tensor        # (B, 1, H, W) log of the expected |depth error| in metres

# the initial expected error of the uncertainty head (metres)
INIT_ERROR_M = 0.1


class PretrainedMismatchWarning(UserWarning):
    """A local pretrained file left some backbone weights missing or had extra keys."""


@dataclass
class PretrainedReport:
    """How a local pretrained file went into the backbone."""

    path: str
    loaded: int                               # backbone tensors taken from the file
    missing: list[str] = field(default_factory=list)     # backbone keys not in the file
    unexpected: list[str] = field(default_factory=list)  # file keys the backbone has no use for
    skipped: int = 0          # non-encoder entries of a whole student state dict (decoders)

    def __str__(self) -> str:
        def few(keys: list[str]) -> str:
            return ", ".join(keys[:5]) + (f", ... ({len(keys)} in all)" if len(keys) > 5 else "")

        text = f"{self.path}: loaded {self.loaded} backbone tensors"
        if self.missing:
            text += f"; missing {len(self.missing)} (left at init): {few(self.missing)}"
        if self.unexpected:
            text += f"; unexpected {len(self.unexpected)} (ignored): {few(self.unexpected)}"
        if self.skipped:
            text += f"; skipped {self.skipped} non-encoder entries of a student state dict"
        return text


def read_state_dict(path: str | Path) -> dict[str, Tensor]:
    """A state dict from a local file: a raw state dict, a checkpoint holding one under
    'model' / 'state_dict' / 'model_state_dict', or a ``.safetensors`` file. Never
    unpickles arbitrary objects (``weights_only=True``); errors name the file."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise InputError(f"model.pretrained: {path} is not a file")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            return dict(load_file(str(path), device="cpu"))
        except Exception as err:  # safetensors raises its own error types
            raise InputError(f"{path}: not a readable safetensors file ({err})") from err
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # UnpicklingError, RuntimeError (bad zip), EOFError, ...
        raise InputError(f"{path}: not a PyTorch state dict or checkpoint readable with "
                         f"torch.load(weights_only=True) ({type(err).__name__}: {err})") from err

    def is_state_dict(x: Any) -> bool:
        return (isinstance(x, Mapping) and len(x) > 0
                and all(isinstance(k, str) and isinstance(v, Tensor) for k, v in x.items()))

    if is_state_dict(obj):
        return dict(obj)
    if isinstance(obj, Mapping):
        for key in _CHECKPOINT_KEYS:
            if is_state_dict(obj.get(key)):
                return dict(obj[key])
    raise InputError(f"{path}: expected a state dict (parameter names -> tensors) or a "
                     f"checkpoint with one under {list(_CHECKPOINT_KEYS)}; got "
                     f"{type(obj).__name__}"
                     + (f" with keys {sorted(map(str, obj))[:10]}" if isinstance(obj, Mapping)
                        else ""))


def _normalise_key(key: str) -> str:
    # timm's FeatureListNet flattens 'stages.0' into 'stages_0'; a classifier checkpoint of
    # the same model keeps 'stages.0'. Comparing with '_' read as '.' matches both.
    return key.replace("_", ".")


def load_pretrained(encoder: nn.Module, path: str | Path) -> PretrainedReport:
    """Load a local file into a timm features backbone and report what matched.

    Accepts a state dict of the features backbone, of the timm classifier model (its head
    keys are reported as unexpected), of a whole :class:`Student` (its ``encoder.`` part is
    used) or a checkpoint holding any of these. Raises ValueError naming the file when no
    key matches or a matched tensor has the wrong shape (a different backbone); otherwise
    warns with :class:`PretrainedMismatchWarning` about missing / unexpected keys.
    """
    state = read_state_dict(path)
    cleaned: dict[str, Tensor] = {}
    for key, value in state.items():
        stripped = True
        while stripped:
            stripped = False
            for prefix in _WRAPPER_PREFIXES:
                if key.startswith(prefix):
                    key, stripped = key[len(prefix):], True
        cleaned[key] = value
    skipped = 0
    if any(k.startswith("encoder.") for k in cleaned):
        encoder_part = {k[len("encoder."):]: v for k, v in cleaned.items()
                        if k.startswith("encoder.")}
        skipped = len(cleaned) - len(encoder_part)
        cleaned = encoder_part

    own = encoder.state_dict()
    by_norm = {_normalise_key(k): k for k in own}
    exact_only = len(by_norm) != len(own)  # '_' vs '.' would be ambiguous for this model
    matched: dict[str, Tensor] = {}
    unexpected: list[str] = []
    for key, value in cleaned.items():
        target = key if key in own else (None if exact_only else by_norm.get(_normalise_key(key)))
        if target is None or target in matched:
            unexpected.append(key)
        else:
            matched[target] = value
    path_text = str(Path(path).expanduser())
    if not matched:
        raise InputError(f"{path_text}: none of its {len(cleaned)} keys fit the backbone "
                         f"(file keys start {sorted(cleaned)[:3]}, backbone keys start "
                         f"{sorted(own)[:3]}); is it a checkpoint of a different backbone?")
    wrong = [f"{k} {tuple(v.shape)} (backbone {tuple(own[k].shape)})"
             for k, v in matched.items() if v.shape != own[k].shape]
    if wrong:
        raise InputError(f"{path_text}: {len(wrong)} tensors have the wrong shape for this "
                         f"backbone, e.g. {'; '.join(wrong[:3])}")
    result = encoder.load_state_dict(matched, strict=False)
    report = PretrainedReport(path_text, len(matched), sorted(result.missing_keys),
                              sorted(unexpected), skipped)
    if report.missing or report.unexpected:
        warnings.warn(str(report), PretrainedMismatchWarning, stacklevel=2)
    return report


def feature_indices(backbone: str, backbone_kwargs: Mapping[str, Any] | None = None
                    ) -> tuple[int, ...]:
    """timm ``out_indices`` of the backbone's features at strides 4, 8, 16, 32 (the deepest
    one where a stride repeats), read from ``feature_info``. ConfigError when one is absent."""
    kwargs = dict(backbone_kwargs or {})
    try:  # a meta-device probe allocates nothing
        with torch.device("meta"):
            probe = timm.create_model(backbone, pretrained=False, features_only=True, **kwargs)
    except Exception:  # a model whose init cannot run on 'meta': probe on the CPU instead
        probe = timm.create_model(backbone, pretrained=False, features_only=True, **kwargs)
    info = probe.feature_info
    reductions = info.reduction()
    indices = list(getattr(info, "out_indices", range(len(reductions))))
    chosen = []
    for stride in FEATURE_STRIDES:
        at = [indices[i] for i, r in enumerate(reductions) if r == stride]
        if not at:
            raise ConfigError(f"model.backbone: {backbone} has features at strides "
                              f"{reductions}; the student needs {list(FEATURE_STRIDES)}")
        chosen.append(at[-1])
    return tuple(chosen)


class Student(nn.Module):
    """Backbone -> two decoders -> depth (ReLU, metres) and segmentation heads.

    ``encoder_frozen`` (set by :func:`freeze_encoder`) keeps the backbone out of autograd
    and in eval mode (norm statistics fixed) even when ``train()`` is called.
    """

    def __init__(self, cfg: StudentConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = timm.create_model(
            cfg.backbone, pretrained=False, features_only=True,
            out_indices=feature_indices(cfg.backbone, cfg.backbone_kwargs),
            **cfg.backbone_kwargs)
        reductions = list(self.encoder.feature_info.reduction())
        if reductions != list(FEATURE_STRIDES):
            raise ConfigError(f"model.backbone: {cfg.backbone} gave features at strides "
                              f"{reductions}, expected {list(FEATURE_STRIDES)}")
        self.encoder_channels: tuple[int, ...] = tuple(self.encoder.feature_info.channels())
        # a few timm families (e.g. Swin) return channels-last features
        self._nhwc_features = str(getattr(self.encoder, "output_fmt", "NCHW")).endswith("NHWC")

        decoder_cls = get_decoder(cfg.decoder)
        self.depth_decoder = decoder_cls(self.encoder_channels, cfg.decoder_channels)
        self.seg_decoder = decoder_cls(self.encoder_channels, cfg.decoder_channels)
        width = self.depth_decoder.out_channels
        self.depth_head = nn.Conv2d(width, 1, kernel_size=3, padding=1)
        self.seg_head = nn.Conv2d(width, cfg.num_classes, kernel_size=3, padding=1)
        # start at a plausible depth so the ReLU passes gradient at (almost) every pixel
        nn.init.constant_(self.depth_head.bias, cfg.init_depth)
        self.log_b_head = None
        if cfg.uncertainty:
            self.log_b_head = nn.Conv2d(width, 1, kernel_size=3, padding=1)
            nn.init.zeros_(self.log_b_head.weight)
            nn.init.constant_(self.log_b_head.bias, math.log(INIT_ERROR_M))

        self.max_depth = cfg.max_depth
        self.encoder_frozen = False
        self.pretrained_report: PretrainedReport | None = None
        if cfg.pretrained is not None:
            self.pretrained_report = load_pretrained(self.encoder, cfg.pretrained)

    def forward(self, image: Tensor) -> StudentOutput | UncertainStudentOutput:
        """``image``: (B, 3, H, W) normalised RGB -> :class:`StudentOutput` at (H, W)."""
        features = self.encoder(image)
        if self._nhwc_features:
            features = [f.permute(0, 3, 1, 2) for f in features]
        depth_features = self.depth_decoder(features)
        depth = self.depth_head(depth_features)
        if self.max_depth is None:
            depth = torch.relu(depth)
        else:
            depth = depth.clamp(0.0, self.max_depth)
        seg = self.seg_head(self.seg_decoder(features))
        # bilinear weights are convex, so the upsampled depth stays in [0, max_depth]
        size = image.shape[-2:]
        depth = F.interpolate(depth, size=size, mode="bilinear", align_corners=False)
        seg = F.interpolate(seg, size=size, mode="bilinear", align_corners=False)
        if self.log_b_head is not None:
            log_b = F.interpolate(self.log_b_head(depth_features), size=size, mode="bilinear",
                                  align_corners=False)
            return UncertainStudentOutput(depth, seg, log_b)
        return StudentOutput(depth, seg)

    def train(self, mode: bool = True) -> Student:
        super().train(mode)
        if self.encoder_frozen:
            self.encoder.eval()
        return self


@dataclass
class StudentConfig:
    """``conf/model/*.yaml`` (keys == fields)."""

    backbone: str = "efficientvit_b1"     # any timm model with features at strides 4..32
    pretrained: str | None = None         # local state dict / checkpoint; never downloaded
    decoder: str = "transposed_conv"      # a name in distill.models.registry
    decoder_channels: tuple[int, ...] = (80, 56, 32)   # decoder widths at strides 16, 8, 4
    num_classes: int = len(CLASSES)
    max_depth: float | None = None        # clamp the depth output to [0, max_depth] metres
    init_depth: float = 2.0               # initial depth-head bias, metres
    backbone_kwargs: dict[str, Any] = field(default_factory=dict)  # more timm arguments
    uncertainty: bool = False             # a third head: log of the expected |depth error|

    def __post_init__(self) -> None:
        if not isinstance(self.backbone, str) or not timm.is_model(self.backbone):
            raise ConfigError(f"model.backbone: {self.backbone!r} is not a timm model name "
                              f"(see timm.list_models())")
        if self.pretrained is not None:
            if not isinstance(self.pretrained, str | Path):
                raise ConfigError(f"model.pretrained: expected a local file path or null, "
                                  f"got {self.pretrained!r}")
            self.pretrained = str(self.pretrained) or None
        channels = self.decoder_channels
        if (not isinstance(channels, list | tuple) or len(channels) != 3
                or not all(isinstance(c, int) and c >= 1 for c in channels)):
            raise ConfigError(f"model.decoder_channels: expected 3 positive integers (widths "
                              f"at strides 16, 8, 4), got {channels!r}")
        self.decoder_channels = tuple(channels)
        if not isinstance(self.num_classes, int) or self.num_classes < 1:
            raise ConfigError(f"model.num_classes: expected a positive integer, "
                              f"got {self.num_classes!r}")
        if self.max_depth is not None and not self.max_depth > 0:
            raise ConfigError(f"model.max_depth: expected > 0 metres or null, "
                              f"got {self.max_depth!r}")
        if not self.init_depth >= 0:
            raise ConfigError(f"model.init_depth: expected >= 0 metres, got {self.init_depth!r}")
        if not isinstance(self.uncertainty, bool):
            raise ConfigError(f"model.uncertainty: expected true or false, "
                              f"got {self.uncertainty!r}")
        if not isinstance(self.backbone_kwargs, Mapping):
            raise ConfigError(f"model.backbone_kwargs: expected a mapping, "
                              f"got {self.backbone_kwargs!r}")
        reserved = sorted(set(self.backbone_kwargs) & set(_RESERVED_BACKBONE_KWARGS))
        if reserved:
            raise ConfigError(f"model.backbone_kwargs: {reserved} are set by the student "
                              f"(use model.pretrained for local weights)")
        self.backbone_kwargs = dict(self.backbone_kwargs)


def build_student(cfg: StudentConfig | Mapping[str, Any] | None = None) -> Student:
    """A :class:`Student` from a :class:`StudentConfig` or a ``model`` config section."""
    if not isinstance(cfg, StudentConfig):
        cfg = to_dataclass(StudentConfig, cfg, "model")
    return Student(dataclasses.replace(cfg))


def parameter_counts(model: Student) -> dict[str, int]:
    """Parameter counts: ``encoder``, ``decoders`` (both decoders and heads), ``total``."""
    encoder = sum(p.numel() for p in model.encoder.parameters())
    total = sum(p.numel() for p in model.parameters())
    return {"encoder": encoder, "decoders": total - encoder, "total": total}


def param_groups(model: Student, lr: float, encoder_lr_mult: float = 0.1,
                 weight_decay: float = 1e-4) -> list[dict[str, Any]]:
    """AdamW parameter groups: encoder at ``lr * encoder_lr_mult``, the rest at ``lr``; no
    weight decay on 1-d parameters (biases, norm weights). Every parameter is in exactly
    one group, frozen ones included (they join in once unfrozen). Groups carry a ``name``."""
    if not lr > 0 or not encoder_lr_mult >= 0 or not weight_decay >= 0:
        raise InputError(f"param_groups: expected lr > 0, encoder_lr_mult >= 0, "
                         f"weight_decay >= 0; got {lr}, {encoder_lr_mult}, {weight_decay}")
    groups = {
        "encoder.decay": (lr * encoder_lr_mult, weight_decay),
        "encoder.no_decay": (lr * encoder_lr_mult, 0.0),
        "decoder.decay": (lr, weight_decay),
        "decoder.no_decay": (lr, 0.0),
    }
    members: dict[str, list[nn.Parameter]] = {name: [] for name in groups}
    for name, param in model.named_parameters():
        part = "encoder" if name.startswith("encoder.") else "decoder"
        members[f"{part}.{'decay' if param.ndim > 1 else 'no_decay'}"].append(param)
    return [{"name": name, "params": members[name], "lr": group_lr, "weight_decay": wd}
            for name, (group_lr, wd) in groups.items() if members[name]]


def freeze_encoder(model: Student, frozen: bool) -> None:
    """Freeze (no gradients, eval-mode norms) or unfreeze the backbone, e.g. for the
    paper's first 5 epochs. The decoders and heads are untouched."""
    model.encoder_frozen = bool(frozen)
    model.encoder.requires_grad_(not frozen)
    model.train(model.training)
