"""The safety supervisor: doubt from the robot's own sensors becomes a speed limit, and a
robot that doubts stops (stuck) instead of driving into its doubt (collision)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from distill.cli.main import main
from distill.runtime.supervisor import Supervisor, SupervisorConfig, disagreement


def test_disagreement_counts_learned_pixels_off_the_tof():
    tof = np.full((10, 10), 2.0, np.float32)
    valid = np.ones((10, 10), bool)
    learned = tof.copy()
    learned[:3] = 2.5                                   # 30 % off by 25 %
    assert disagreement(learned, tof, valid, 0.15, 50) == pytest.approx(0.3)
    assert disagreement(learned, tof, valid, 0.3, 50) == 0.0
    assert disagreement(learned, tof, valid & (np.arange(10) < 4)[:, None], 0.15, 50) is None
    assert disagreement(None, tof, valid, 0.15, 50) is None


def test_the_limit_falls_with_smoothed_doubt_and_stays_off_when_disabled():
    sup = Supervisor(SupervisorConfig(enabled=True, window=2, slow_at=0.5,
                                      disagreement_stop=0.5))
    assert sup.update(0.0, None, "ok") == 1.0
    assert sup.update(0.5, None, "ok") == pytest.approx(1.0)     # mean doubt 0.5: slow_at
    assert sup.update(0.5, None, "ok") == 0.0                     # full doubt: stop
    assert sup.update(0.1, None, "ok") == pytest.approx(0.8)      # mean 0.6
    assert sup.update(0.0, 0.5, "ok") == pytest.approx(0.8)       # the uncertainty head: 1
    assert Supervisor(SupervisorConfig(enabled=True, window=1)).update(None, None, "lost") == 0
    off = Supervisor(SupervisorConfig())
    assert off.update(1.0, 1.0, "lost") == 1.0 and off.stats()["stopped"] == 0
    assert sup.stats() == {"frames": 5, "slowed": 3, "stopped": 1}
    with pytest.raises(ValueError, match="slow_at"):
        SupervisorConfig(slow_at=1.0)


SHORT = ["scene.length=4.0", "scene.pillars=[[2.0,1,0.45,0.4]]", "episode.timeout_s=20",
         "rig.width=128", "rig.height=96", "episode.pose_noise=[0.0,0.0,0.05]", "gif=false",
         "config=L+D", "seeds=1"]


def test_a_student_that_contradicts_the_tof_stops_instead_of_colliding(tmp_path, far_student):
    # a metric "student" that sees everything at 20 m: its depth contradicts every valid ToF
    # pixel, so the supervisor stops the robot: stuck, never success, and no collision
    b = far_student
    for name, over in (("off", []), ("on", ["supervisor=on"])):
        assert main(["sim", *SHORT, "sources=[student]", f"bundle={b}", *over,
                     f"out={tmp_path}/{name}"]) == 0
    off = json.loads((tmp_path / "off" / "sim.json").read_text())["episodes"][0]
    on = json.loads((tmp_path / "on" / "sim.json").read_text())["episodes"][0]
    assert off["supervisor"]["stopped"] == 0
    assert on["outcome"] == "stuck" and on["collisions"] == 0
    assert on["supervisor"]["stopped"] > 0.8 * on["steps"]
    assert on["path_m"] < 0.1


def test_the_limit_as_nav2_speed_limit_fields():
    from distill.runtime.ros_messages import SPEED_LIMIT_STOP_PERCENT, speed_limit_fields

    # Nav2's controller server reads 0.0 as no limit: no doubt is 0.0, a stop the least
    assert speed_limit_fields(1.0) == {"percentage": True, "speed_limit": 0.0}
    assert speed_limit_fields(0.4) == {"percentage": True, "speed_limit": 40.0}
    assert speed_limit_fields(0.0)["speed_limit"] == SPEED_LIMIT_STOP_PERCENT > 0
    with pytest.raises(ValueError, match="fraction"):
        speed_limit_fields(1.5)
