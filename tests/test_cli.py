"""The distill command line: help at every level, clean errors, --cfg, positional args."""

from __future__ import annotations

import subprocess
import sys

import pytest

from distill.cli.main import COMMANDS, main
from distill.data.framestore import FrameStore


def test_top_level_and_group_help(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "distill <group> <command>" in out and "synth" in out and "convert-rosbag" in out
    assert main(["data"]) == 0
    assert "commands:" in capsys.readouterr().out


@pytest.mark.parametrize("group,name", [(g, n) for g in COMMANDS for n in COMMANDS[g]])
def test_every_command_has_help(capsys, group, name):
    argv = [group] + ([name] if name else [])
    assert main([*argv, "--help"]) == 0
    out = capsys.readouterr().out
    assert f"usage: distill {' '.join(argv)}" in out and "defaults (" in out


def test_unknown_things_exit_2_with_a_message(capsys):
    assert main(["nope"]) == 2
    assert "unknown group 'nope'" in capsys.readouterr().err
    assert main(["data", "synthesise"]) == 2
    assert "unknown command" in capsys.readouterr().err
    assert main(["data", "synth", "scene=atlantis", "out=x"]) == 2
    assert "scene=atlantis: no such option" in capsys.readouterr().err
    assert main(["data", "synth", "--verbose"]) == 2
    assert main(["data", "synth"]) == 2
    assert "out: give the output folder" in capsys.readouterr().err


def test_cfg_prints_the_composed_config(capsys):
    assert main(["data", "synth", "out=somewhere", "scene=lobby", "--cfg"]) == 0
    out = capsys.readouterr().out
    assert "name: lobby" in out and "out: somewhere" in out


def test_synth_then_show_through_the_console_script(tmp_path):
    out = tmp_path / "store"
    cmd = [sys.executable, "-m", "distill", "data", "synth", str(out), "frames=2", "workers=0",
           "rig.width=32", "rig.height=24", "scene=nav_corridor"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "ToF invalid fraction" in r.stdout
    assert len(FrameStore(out)) == 2
    r = subprocess.run([sys.executable, "-m", "distill", "data", "show", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (out / "contact_sheet.png").is_file()
    r = subprocess.run([sys.executable, "-m", "distill", "data", "show", str(tmp_path / "none")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not a frame store" in r.stderr


def test_train_is_a_single_command_group(capsys):
    assert main(["train", "--help"]) == 0
    out = capsys.readouterr().out
    assert "usage: distill train" in out and "model: " in out and "mobilenetv3_small" in out
    assert main(["train", "--cfg", "data=somewhere"]) == 0
    assert "data: somewhere" in capsys.readouterr().out
    assert main(["train", "trainer.nope=1"]) == 2
