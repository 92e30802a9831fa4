"""`distill eval` under torchrun: two ranks, each evaluating every other batch, give the
one-process metrics.json exactly (depth, the near-range bands, the regions, mIoU, the worst
frames), the same worst_frames.png, and one progress bar."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import cv2
import numpy as np
from conftest import frame_arrays, make_meta

from distill.cli.main import main
from distill.data.framestore import FrameStoreWriter

N = 11


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _case(tmp_path):
    store, preds = tmp_path / "store", tmp_path / "preds" / "seq"
    preds.mkdir(parents=True)
    with FrameStoreWriter(store, make_meta()) as w:
        for i in range(N):
            a = frame_arrays(i)
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **a)
            rng = np.random.default_rng(100 + i)
            np.save(preds / f"{i:06d}.npy", (a["gt"] * rng.uniform(0.7, 1.3, a["gt"].shape))
                    .astype(np.float32))
            cv2.imwrite(str(preds / f"{i:06d}.seg.png"),
                        np.where(rng.uniform(size=a["seg"].shape) < 0.7, a["seg"],
                                 rng.integers(0, 6, a["seg"].shape)).astype(np.uint8))
    return store, preds.parent


ARGS = ["split=null", "batch_size=2", "metrics.bands=[[0.3,1.0],[1.0,3.0]]",
        "metrics.regions={floor:[0.3,4.0],tof_holes:[0.3,4.0]}", "metrics.worst_k=2"]


def test_two_ranks_give_the_one_process_metrics_exactly(tmp_path):
    store, preds = _case(tmp_path)
    one = tmp_path / "one"
    assert main(["eval", f"predictions={preds}", f"data={store}", f"out={one}",
                 "progress=false", *ARGS]) == 0
    two = tmp_path / "two"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_addr", "127.0.0.1", "--master_port", str(_free_port()),
           "-m", "distill", "eval", f"predictions={preds}", f"data={store}", f"out={two}",
           *ARGS]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.count("wrote ") == 1 and "2 processes" in r.stdout   # rank 0 alone
    assert "(2 ranks)" in r.stderr and not list(two.glob(".progress-*"))
    a = json.loads((one / "metrics.json").read_text())
    b = json.loads((two / "metrics.json").read_text())
    assert (a.pop("run")["processes"], b.pop("run")["processes"]) == (1, 2)
    assert a["depth"]["images"] == N and set(a["bands"]) == {"0.3-1.0", "1.0-3.0"}
    assert a["seg"] is not None and a["regions"]["tof_holes"]["images"] > 0
    assert b == a      # every number, to the last bit
    # the same worst frames, pictured from the same predictions
    assert (two / "worst_frames.png").read_bytes() == (one / "worst_frames.png").read_bytes()


def test_a_trained_student_under_two_ranks_gives_one_process_metrics_exactly(tmp_path):
    """The same with a network: each rank predicts the batches one process would, so with
    the same threads per process the predictions, and every metric, are the same bits."""
    from distill.config import compose
    from distill.train.trainer import train

    store, _ = _case(tmp_path)
    train(compose("train", [f"data={store}", f"runs_root={tmp_path / 'runs'}",
                            "dataset.split=null", "dataset.loader.num_workers=0",
                            "dataset.size=[32,48]", "dataset.loader.batch_size=2",
                            "model=mobilenetv3_small", "trainer.freeze_encoder_epochs=0",
                            "trainer.progress=false", "trainer.image_every_steps=null",
                            "trainer.max_steps=1", "trainer.val_every_steps=null"]))
    ckpt = tmp_path / "runs" / "default" / "main" / "checkpoints" / "last.pt"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    outs = {}
    for n in (1, 2):
        outs[n] = tmp_path / f"eval{n}"
        launch = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
                  "--master_addr", "127.0.0.1", "--master_port", str(_free_port())] \
            if n == 2 else [sys.executable]
        r = subprocess.run([*launch, "-m", "distill", "eval", f"checkpoint={ckpt}",
                            f"data={store}", f"out={outs[n]}", "progress=false", *ARGS],
                           capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
    a, b = (json.loads((outs[n] / "metrics.json").read_text()) for n in (1, 2))
    a.pop("run"), b.pop("run")
    assert a["depth"]["images"] == N and a["seg"] is not None
    assert b == a
