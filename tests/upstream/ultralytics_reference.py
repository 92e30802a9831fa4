"""Run in the upstream environment (.venv-upstream, ``make .venv-upstream/.installed``):
export a YOLOv8n with random weights with ultralytics' own exporter (plain and nms=True) at
a small imgsz, and write what ultralytics' own predictor finds on one frame.

    python tests/upstream/ultralytics_reference.py OUT

OUT gets ``yolov8n.onnx``, ``yolov8n_nms.onnx``, ``frame.npy`` (RGB, 48 x 64) and
``reference.json`` (boxes x0, y0, x1, y1 in the frame's pixels, scores, class ids, per
export). The random head is rescaled so that boxes of many sizes and scores that depend on
the image come out (a fresh head's bias makes every score about 1e-4 and every box the
whole frame). No network: the model is built from ultralytics' own yolov8n.yaml.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import torch
from ultralytics import YOLO

IMGSZ, CONF, IOU, MAX_DET = 64, 0.25, 0.45, 100


def model() -> YOLO:
    torch.manual_seed(0)
    m = YOLO("yolov8n.yaml")
    head = m.model.model[-1]
    with torch.no_grad():
        for seq in head.cv3:           # class scores
            seq[-1].weight.mul_(20.0)
            torch.nn.init.normal_(seq[-1].bias, 0.0, 0.3)
        for seq in head.cv2:           # box distances: a few bins each
            seq[-1].weight.mul_(0.05)
            bins = torch.arange(seq[-1].bias.numel()) % head.reg_max
            seq[-1].bias.copy_(-0.8 * bins + torch.randn(bins.shape))
    return m


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    np.save(out / "frame.npy", rgb)
    ref = {}
    for name, nms in (("yolov8n", False), ("yolov8n_nms", True)):
        work = out / f"work_{name}"        # the exporter writes beside the model's name
        work.mkdir(exist_ok=True)
        os.chdir(work)
        m = model()
        path = Path(m.export(format="onnx", imgsz=IMGSZ, simplify=False, dynamic=False,
                             nms=nms, conf=CONF, iou=IOU, max_det=MAX_DET))
        shutil.move(str(path), out / f"{name}.onnx")
        res = YOLO(str(out / f"{name}.onnx"), task="detect").predict(
            rgb[..., ::-1].copy(), imgsz=IMGSZ, conf=CONF, iou=IOU, max_det=MAX_DET,
            verbose=False)[0]   # the predictor takes BGR, as cv2 reads it
        ref[name] = {"boxes": res.boxes.xyxy.tolist(), "scores": res.boxes.conf.tolist(),
                     "classes": res.boxes.cls.int().tolist()}
    (out / "reference.json").write_text(json.dumps(ref))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
