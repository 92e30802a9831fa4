"""`distill label` across processes: ``shard=k/n`` shares, resuming a killed share, the
last share recording the teacher, ``finalize=true``, and two ranks under ``torchrun``
writing the same bytes as one process."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import frame_arrays, make_meta

from distill.cli.main import main
from distill.config import ConfigError
from distill.data.framestore import FrameStore, FrameStoreWriter, write_meta
from distill.data.shard import Shard, parse_shard, resolve_shard
from distill.teachers.label import finalize, label
from distill.teachers.sim_teacher import SimTeacher

N = 11   # frames: batches of 2 give 6 batches, the last one short


def _store(root: Path) -> Path:
    meta = make_meta(modalities=("rgb", "tof", "conf", "gt", "seg", "scan"))
    with FrameStoreWriter(root, meta) as w:
        for i in range(N):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0),
                    **{k: v for k, v in frame_arrays(i).items() if k != "teacher"})
    return root


def _labels(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "seq" / "teacher").glob("*.npy"))}


class Counting(SimTeacher):
    """The simulated teacher, counting the frames it labels; ``fail_after`` calls, it dies
    as a killed process would (after writing what it had labelled before)."""

    def __init__(self, fail_after: int | None = None):
        super().__init__()
        self.seen: list[int] = []
        self.fail_after = fail_after

    def predict(self, rgb, frames):
        if self.fail_after is not None and len(self.seen) >= self.fail_after:
            raise KeyboardInterrupt("killed")
        self.seen += [f.ref.index for f in frames]
        return super().predict(rgb, frames)


def test_a_shard_is_every_nth_batch_and_the_shares_cover_each_frame_once():
    items = list(range(N))
    shares = [Shard(k, 3, "shard").batches(items, 2) for k in range(3)]
    assert shares[0] == [[0, 1], [6, 7]] and shares[2] == [[4, 5], [10]]
    assert sorted(i for s in shares for b in s for i in b) == items
    assert parse_shard("2/4") == Shard(2, 4, "shard") and not parse_shard(None).split
    for bad in ("4/4", "1of4", "-1/2"):
        with pytest.raises(ConfigError, match="shard="):
            parse_shard(bad)
    assert resolve_shard(None, 1, 2) == Shard(1, 2, "torchrun")
    with pytest.raises(ConfigError, match="under torchrun"):
        resolve_shard("0/2", 1, 2)


def test_two_shards_write_one_process_labels_and_the_last_records_the_teacher(tmp_path):
    one = _store(tmp_path / "one")
    label(one, SimTeacher(), batch_size=2, progress=False)
    two = _store(tmp_path / "two")
    first = label(two, SimTeacher(), batch_size=2, progress=False, shard=Shard(1, 2, "shard"))
    assert (first["share"], first["labelled"], first["finalized"]) == (5, 5, False)
    assert "6 of 11 frames have no label" in first["waiting"]
    assert FrameStore(two).meta.teacher_kind is None   # no reader sees half the labels
    last = label(two, SimTeacher(), batch_size=2, progress=False, shard=Shard(0, 2, "shard"))
    assert (last["share"], last["finalized"]) == (6, True)
    assert _labels(two) == _labels(one) and len(_labels(one)) == N
    meta = FrameStore(two).meta
    assert (meta.teacher_kind, meta.teacher_name) == ("relative_depth", "simulated_relative_depth")
    assert not (two / "label.json").exists() and not (two / ".label_shares").exists()


def test_a_killed_shard_resumes_without_relabelling_or_missing_a_frame(tmp_path):
    root = _store(tmp_path / "s")
    dying = Counting(fail_after=2)     # two batches of its share, then killed
    with pytest.raises(KeyboardInterrupt):
        label(root, dying, batch_size=2, progress=False, shard=Shard(0, 2, "shard"))
    again = Counting()
    res = label(root, again, batch_size=2, progress=False, shard=Shard(0, 2, "shard"))
    share = [i for b in Shard(0, 2).batches(list(range(N)), 2) for i in b]
    assert sorted(dying.seen + again.seen) == share     # each frame of the share once
    assert (res["labelled"], res["kept"]) == (len(again.seen), len(dying.seen))


def test_overwrite_waits_for_every_shard_even_where_old_labels_fill_the_store(tmp_path):
    root = _store(tmp_path / "s")
    label(root, SimTeacher(), batch_size=2, progress=False)
    new = SimTeacher(seed=1)
    new.name = "other"
    res = label(root, new, batch_size=2, overwrite=True, progress=False,
                shard=Shard(0, 2, "shard"))
    # every frame has a file, but half of them are the old teacher's: not recorded yet
    assert not res["finalized"] and res["waiting"] == "shards 1/2 have not finished"
    assert FrameStore(root).meta.teacher_name is None
    res = label(root, new, batch_size=2, overwrite=True, progress=False,
                shard=Shard(1, 2, "shard"))
    assert res["finalized"] and FrameStore(root).meta.teacher_name == "other"


def test_finalize_records_the_teacher_only_when_every_frame_has_its_label(tmp_path, capsys):
    root = _store(tmp_path / "s")
    with pytest.raises(ConfigError, match="no labelling to finalize"):
        finalize(root)
    label(root, SimTeacher(), batch_size=4, progress=False, shard=Shard(0, 3, "shard"))
    assert main(["label", f"store={root}", "finalize=true"]) == 1
    assert "not finalized: 7 of 11 frames have no label" in capsys.readouterr().out
    # a run killed after its last label but before dataset.yaml: finalize=true finishes it
    label(root, SimTeacher(), batch_size=4, progress=False)
    meta = FrameStore(root).meta
    write_meta(root, type(meta)(**{**meta.__dict__, "modalities": meta.modalities[:-1],
                                   "teacher_kind": None, "teacher_name": None}))
    (root / "label.json").write_text(json.dumps({"kind": "relative_depth",
                                                 "name": "simulated_relative_depth"}))
    assert main(["label", f"store={root}", "finalize=true"]) == 0
    assert FrameStore(root).meta.teacher_name == "simulated_relative_depth"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_ranks_under_torchrun_write_the_bytes_of_one_process(tmp_path):
    one = _store(tmp_path / "one")
    assert main(["label", f"store={one}", "batch_size=2", "progress=false"]) == 0
    two = _store(tmp_path / "two")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_addr", "127.0.0.1", "--master_port", str(_free_port()),
           "-m", "distill", "label", f"store={two}", "batch_size=2"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "11 frames labelled, 0 kept (of 11) over 2 ranks" in r.stdout
    assert "label simulated_relative_depth (2 ranks)" in r.stderr     # one bar, rank 0's
    assert _labels(two) == _labels(one) and len(_labels(two)) == N
    assert FrameStore(two).meta.teacher_name == "simulated_relative_depth"
    assert not list(two.glob(".progress-*")) and not (two / "label.json").exists()


def test_torchrun_resumes_what_a_killed_group_left_and_relabels_nothing(tmp_path):
    """The store as a killed group leaves it (the marker, no teacher in dataset.yaml, some
    batches of each rank on disk): two ranks again label only the missing frames, and the
    result is one process's, byte for byte."""
    one = _store(tmp_path / "one")
    label(one, SimTeacher(), batch_size=2, progress=False)
    two = _store(tmp_path / "two")
    label(two, SimTeacher(), batch_size=2, progress=False, shard=Shard(0, 2, "shard"))
    label(two, SimTeacher(), batch_size=2, progress=False, shard=Shard(1, 2, "shard"))
    for i in (3, 9, 10):            # rank 1's second batch (half) and rank 0's last one
        (two / "seq" / "teacher" / f"{i:06d}.npy").unlink()
    meta = FrameStore(two).meta
    write_meta(two, type(meta)(**{**meta.__dict__, "modalities": meta.modalities[:-1],
                                  "teacher_kind": None, "teacher_name": None}))
    (two / "label.json").write_text(json.dumps({"kind": "relative_depth",
                                                "name": "simulated_relative_depth"}))
    before = {p.name: p.stat().st_mtime_ns for p in (two / "seq" / "teacher").glob("*.npy")}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_addr", "127.0.0.1", "--master_port", str(_free_port()),
           "-m", "distill", "label", f"store={two}", "batch_size=2", "progress=false"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "3 frames labelled, 8 kept (of 11) over 2 ranks" in r.stdout
    after = {p.name: p.stat().st_mtime_ns for p in (two / "seq" / "teacher").glob("*.npy")}
    assert {k: after[k] for k in before} == before        # nothing labelled twice
    assert _labels(two) == _labels(one)                  # nothing missing, the same bytes
    assert FrameStore(two).meta.teacher_name == "simulated_relative_depth"


def test_each_rank_takes_its_own_gpu_and_a_missing_cuda_provider_is_named():
    from distill.data.distributed import rank_device
    from distill.teachers.label import onnx_providers

    assert rank_device("cuda", 3) == "cuda:3" and rank_device("cuda", None) == "cuda"
    assert rank_device("cuda:0", 3) == "cuda:0" and rank_device("cpu", 1) == "cpu"
    assert onnx_providers("cpu") == ["CPUExecutionProvider"]
    import onnxruntime as ort

    if "CUDAExecutionProvider" in ort.get_available_providers():
        assert onnx_providers("cuda:1")[0] == ("CUDAExecutionProvider", {"device_id": 1})
    else:
        with pytest.raises(ConfigError, match="no CUDA provider.*onnxruntime-gpu"):
            onnx_providers("cuda:1")
