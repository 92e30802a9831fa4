"""What the SAM and SAM 2 exporters (``export_sam.py``, ``export_sam2.py``) share: their
command line (the model, its checkpoint, the folder to write) and the segmenter YAML they
leave beside the two ONNX files, as ``distill.runtime.segmenter`` reads it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import yaml


def parser(doc: str, model_flag: str, checkpoint_kind: str, **model_opts: Any
           ) -> argparse.ArgumentParser:
    """``model_flag`` (with ``model_opts``), ``--checkpoint`` and ``--out``."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(model_flag, **model_opts)
    ap.add_argument("--checkpoint", type=Path,
                    help=f"its weights ({checkpoint_kind}); random weights without it")
    ap.add_argument("--out", type=Path, required=True, help="the folder to write")
    return ap


def write_yaml(out: Path, stem: str, size: int, resize: str) -> Path:
    """``out/<stem>.yaml`` naming ``encoder.onnx`` and ``decoder.onnx`` at ``size``."""
    path = out / f"{stem}.yaml"
    path.write_text(yaml.safe_dump({"encoder": "encoder.onnx", "decoder": "decoder.onnx",
                                    "input": {"size": [size, size]}, "resize": resize},
                                   sort_keys=False))
    return path


def report(path: Path, what: str, model: Any, checkpoint: Path | None) -> None:
    params = sum(p.numel() for p in model.parameters())
    print(f"{path}: {what}, {params / 1e6:.1f} M weights{'' if checkpoint else ' (random)'}",
          file=sys.stderr)
