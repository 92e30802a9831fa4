"""Bad input, command by command: exit code 2, one line naming the file or field, no
traceback. A bug (any other exception) is not dressed up as bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import frame_arrays, make_meta

from distill.cli.main import main
from distill.data.framestore import FrameStore, FrameStoreWriter


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Things a user might pass by mistake, and a tiny store with a corrupt frame."""
    import cv2

    root = tmp_path_factory.mktemp("bad")
    (root / "notes.txt").write_text("hello\n")
    cv2.imwrite(str(root / "picture.png"), np.zeros((4, 4), np.uint8))
    (root / "folder").mkdir()
    (root / "broken.bag").write_bytes(b"not a bag at all")
    (root / "junk.pt").write_bytes(b"junk")
    torch.save({"weights": torch.ones(2)}, root / "foreign.pt")
    store = root / "store"
    with FrameStoreWriter(store, make_meta()) as w:
        for i in range(4):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    corrupt = root / "corrupt"
    with FrameStoreWriter(corrupt, make_meta()) as w:
        for i in range(4):
            w.write("seq", i, i * 33_000_000, (0.1 * i, 0.0, 0.0), **frame_arrays(i))
    rgb = sorted((corrupt / "seq" / "rgb").iterdir())
    for p in rgb:
        p.write_bytes(p.read_bytes()[:20])   # truncated PNGs
    FrameStore(store)   # valid
    return root


TOPICS = ["rosbag.topics.rgb=/rgb", "rosbag.topics.depth=/depth", "rosbag.topics.odom=/odom",
          "backend.kind=none", "configs=[L]"]
TRAIN = ["model=mobilenetv3_small", "dataset.size=[32,32]", "dataset.loader.batch_size=1",
         "trainer.max_steps=1", "trainer.progress=false", "trainer.val_every_epochs=null"]

# (argv with {root} for the fixture folder, text the one error line must hold)
CASES = [
    # a misspelled scene inside a nested compose
    (["run", "synthetic.scenes=[corridor,lobbby]"],
     "run.synthetic.scenes: unknown scene 'lobbby' (did you mean lobby?)"),
    (["train", "roles.general.scenes=[room]", "runs_root={root}/runs", *TRAIN],
     "roles.general.scenes: unknown scene 'room' (did you mean rooms?)"),
    (["sim", "scene=nav_corridr"], "scene=nav_corridr: no such option (did you mean nav_"),
    (["data", "synth", "out={root}/s", "scene=atlantis"], "scene=atlantis: no such option"),
    # a corrupt frame, found in the main process and by a DataLoader worker
    (["train", "data={root}/corrupt", "runs_root={root}/runs", "dataset.loader.num_workers=0",
      *TRAIN], "corrupt/seq/rgb/000000.png"),
    (["train", "data={root}/corrupt", "runs_root={root}/runs2", "dataset.loader.num_workers=1",
      *TRAIN], "corrupt/seq/rgb/0000"),
    # files that are not bags
    (["run", "rosbag.bag={root}/notes.txt", *TOPICS], "notes.txt: not a ROS bag"),
    (["run", "rosbag.bag={root}/picture.png", *TOPICS], "picture.png: not a ROS bag"),
    (["run", "rosbag.bag={root}/folder", *TOPICS], "folder: a folder, but not a ROS 2 bag"),
    (["run", "rosbag.bag={root}/broken.bag", *TOPICS], "broken.bag: not a readable ROS bag"),
    (["data", "convert-rosbag", "bag={root}/notes.txt", "out={root}/o", "topics.rgb=/a",
      "topics.depth=/b"], "notes.txt: not a ROS bag"),
    (["run", "rosbag.bag={root}/nothere", *TOPICS], "nothere: bag not found"),
    # checkpoints: unreadable, foreign, missing file, missing phase
    (["eval", "checkpoint={root}/junk.pt", "data={root}/store"],
     "junk.pt: not a readable checkpoint (truncated, or not a torch file"),
    (["eval", "checkpoint={root}/foreign.pt", "data={root}/store"],
     "foreign.pt: not a bootstrap-distill checkpoint"),
    (["export", "checkpoint={root}/missing.pt"], "checkpoint={root}/missing.pt: no such "
                                                 "checkpoint file"),
    (["export", "checkpoint=v99", "runs_root={root}/runs"],
     "checkpoint=v99: neither a checkpoint file nor a phase of experiment ablation"),
    (["train", "init_from=nophase", "data={root}/store", "runs_root={root}/runs", *TRAIN],
     "init_from=nophase: neither a checkpoint file nor a phase"),
    # misspelled keys
    (["train", "trainer.max_step=5"], "unknown key trainer.max_step (did you mean "
                                      "trainer.max_steps?)"),
    (["sim", "episode.timeout=3"], "unknown key episode.timeout (did you mean "
                                   "episode.timeout_s?)"),
    (["run", "runtime.costmap.inflation_radiu=0.4"], "runtime.costmap.inflation_radiu"),
    (["run", "runtime=L+D"], "name the configuration (conf/runtime/) with configs="),
    # values of the wrong kind
    (["data", "synth", "out={root}/s", "frames=abc"], "frames=abc: frames must be an integer"),
    (["sim", "seeds=abc"], "seeds=abc: seeds must be an integer"),
    (["train", "trainer.lr=fast"], "trainer.lr=fast: trainer.lr must be a number"),
    (["run", "configs=L"], "configs=L: configs must be a list"),
    (["run", "runtime.costmap.inflation_radius=wide"], "runtime.costmap.inflation_radius"),
    (["data", "synth", "out={root}/s", "frames=-3"], "frames must be >= 1"),
    # missing or wrong things, per command
    (["data", "show", "{root}/folder"], "folder/dataset.yaml: missing"),
    (["data", "show"], "store=<frame store folder> is required"),
    (["data", "convert-nyu", "mat={root}/nothere.mat", "splits={root}/s.mat", "out={root}/o"],
     "nothere.mat: file is missing"),
    (["data", "convert-lilocbench", "root={root}/nothere", "out={root}/o"],
     "nothere: sequence folder not found"),
    (["label", "store={root}/folder", "teacher=sim"], "folder/dataset.yaml: missing"),
    (["label", "store={root}/store", "teacher=onnx", "teacher.path={root}/x.onnx"],
     "x.onnx: ONNX file is missing"),
    (["ablate", "--from", "v55", "--dry-run"], "no phase 'v55'"),
    (["eval", "data={root}/store"], "give exactly one of checkpoint="),
    (["run", "store={root}/folder"], "folder/dataset.yaml: missing"),
    (["run", "synthetic.scenes=[corridor]", "backend.kind=onnxx"],
     "backend.kind=onnxx: one of labels"),
    (["run", "synthetic.scenes=[corridor]", "backend.kind=onnx", "backend.path={root}/nothere"],
     "nothere: expected an export bundle folder"),
    (["sim", "sources=[student]", "bundle={root}/nothere", "seeds=1"],
     "nothere: expected an export bundle folder"),
    (["sim", "config=L+X"], "runtime configuration 'L+X'"),
]


@pytest.mark.parametrize("argv, expected", CASES,
                         ids=[" ".join(a[:2]) + f" #{i}" for i, (a, _) in enumerate(CASES)])
def test_bad_input_is_one_line_and_exit_2(files, argv, expected, capsys, monkeypatch):
    monkeypatch.chdir(files)
    monkeypatch.setenv("DISTILL_LOG", "warning")
    args = [a.replace("{root}", str(files)) for a in argv]
    rc = main(args)
    out, err = capsys.readouterr()
    errors = [ln for ln in err.splitlines() if ln.startswith("distill: error: ")]
    assert rc == 2, err
    assert len(errors) == 1 and "Traceback" not in err, err
    assert expected.replace("{root}", str(files)) in errors[0], errors[0]


def test_a_bug_shows_as_a_bug(monkeypatch):
    """Only the project's own errors become exit 2: a plain ValueError or a ZeroDivisionError
    from inside a command keeps its traceback."""
    import distill.data.show as show

    def broken(_cfg):
        return int("not a number")

    monkeypatch.setattr(show, "run", broken)
    with pytest.raises(ValueError, match="invalid literal"):
        main(["data", "show", "somewhere"])
    monkeypatch.setattr(show, "run", lambda _cfg: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        main(["data", "show", "somewhere"])
