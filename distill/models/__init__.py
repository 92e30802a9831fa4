"""Student networks: a timm backbone with depth and segmentation decoders."""

from __future__ import annotations

from distill.models import decoder as _decoder  # noqa: F401  (registers the decoders)
from distill.models.registry import get_decoder, list_decoders, register_decoder
from distill.models.student import (
    FEATURE_STRIDES,
    PretrainedMismatchWarning,
    PretrainedReport,
    Student,
    StudentConfig,
    StudentOutput,
    UncertainStudentOutput,
    build_student,
    feature_indices,
    freeze_encoder,
    load_pretrained,
    param_groups,
    parameter_counts,
    read_state_dict,
)

__all__ = [
    "FEATURE_STRIDES", "PretrainedMismatchWarning", "PretrainedReport", "Student",
    "StudentConfig", "StudentOutput", "build_student", "feature_indices", "freeze_encoder",
    "get_decoder", "list_decoders", "load_pretrained", "param_groups", "parameter_counts",
    "read_state_dict", "register_decoder", "UncertainStudentOutput",
]
