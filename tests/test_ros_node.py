"""The ROS 2 node's pieces that run without ROS: TF to matrix, message fields, the entry."""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from distill.runtime import ros_node
from distill.runtime.ros_messages import grid_fields, image_fields


def test_tf_transform_to_matrix():
    yaw = 0.7
    tf = NS(transform=NS(translation=NS(x=1.0, y=2.0, z=0.3),
                         rotation=NS(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))
    T = ros_node._matrix(tf)
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 0.3])
    np.testing.assert_allclose(T[:2, :2], [[math.cos(yaw), -math.sin(yaw)],
                                           [math.sin(yaw), math.cos(yaw)]], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_message_fields_shared_with_the_bag_sink():
    d = np.array([[1.5, 0.0]], np.float32)
    f = image_fields(d)
    assert (f["encoding"], f["step"], f["height"], f["width"]) == ("32FC1", 8, 1, 2)
    back = np.frombuffer(f["data"].tobytes(), "<f4")
    assert back[0] == 1.5 and np.isnan(back[1])      # 0 (no depth) is NaN in 32FC1
    g = grid_fields(np.array([[0, 254], [253, 255]], np.uint8), (1.0, -2.0), 0.05)
    assert g["data"].tolist() == [0, 100, 99, -1] and (g["width"], g["height"]) == (2, 2)
    assert (g["origin_x"], g["origin_y"]) == (1.0, -2.0)


def test_the_node_explains_itself_without_ros(capsys):
    try:
        import rclpy  # noqa: F401
        pytest.skip("a ROS 2 install is present")
    except ImportError:
        pass
    assert ros_node.main([]) == 2
    assert "needs a ROS 2 install" in capsys.readouterr().err


def _declarer(declared: dict):
    """``declare(given)``: rclpy's declare_parameter stand-in, recording each default in
    ``declared`` and answering the values in ``given``."""
    def declare(given):
        def f(name, default):
            declared[name] = default
            return given.get(name, default)
        return f
    return declare


def test_every_runtime_setting_is_a_node_parameter():
    """The node declares the named configuration's every setting under its dotted name with
    the configuration's value as default; a given parameter wins, a wrong one is named."""
    declared = {}
    declare = _declarer(declared)

    p, cfg = ros_node.node_config(declare({"config": "A5"}))
    assert p["config"] == "A5" and cfg.class_aware
    assert declared["costmap.inflation_radius"] == 0.15          # A5's own file
    assert declared["safeguards.persistence"] == [3, 5] and declared["cloud.stride"] is None
    assert {"validity.tau", "calibration.metric_policy", "learned_max"} <= set(declared)
    _, cfg = ros_node.node_config(declare({"config": "L+D", "costmap.inflation_radius": 0.4,
                                           "safeguards.persistence": [2, 4],
                                           "cloud.stride": 3, "validity.tau": 1}))
    assert cfg.costmap.inflation_radius == 0.4 and cfg.safeguards.persistence == (2, 4)
    assert cfg.cloud.stride == 3 and cfg.validity.tau == 1.0
    with pytest.raises(ValueError, match="costmap.inflation_radius must be a float"):
        ros_node.node_config(declare({"costmap.inflation_radius": "wide"}))
    with pytest.raises(ValueError, match="inscribed_radius"):
        ros_node.node_config(declare({"costmap.inflation_radius": 0.05}))
    with pytest.raises(ValueError, match="runtime configuration 'L\\+X'"):
        ros_node.node_config(declare({"config": "L+X"}))
    from distill.runtime.pipeline import named_config, with_settings

    with pytest.raises(ValueError, match=r"node: unknown settings \['costmap.inflation'\]"):
        with_settings(named_config("L"), {"costmap.inflation": 0.4}, "node")


def test_the_node_takes_a_detector_and_its_trigger_as_parameters(tmp_path):
    """-p detector:=... (P2) and -p segmenter:=... (P3) for a class-aware configuration;
    the trigger's rules are parameters with TriggerConfig's defaults; what does not fit
    is named."""
    from distill.core.errors import InputError

    declared = {}
    declare = _declarer(declared)

    p, cfg = ros_node.node_config(declare({"config": "A5"}))
    assert p["detector"] == "" and ros_node.node_semantics(p, cfg, declare({})) is None
    given = {"config": "A5", "detector": str(tmp_path / "none.yaml"),
             "trigger.coverage_below": 0.2}
    p, cfg = ros_node.node_config(declare(given))
    with pytest.raises(InputError, match="none.yaml: detector YAML not found"):
        ros_node.node_semantics(p, cfg, declare(given))
    assert declared["trigger.new_track_classes"] == ["person", "glass"]
    assert declared["trigger.coverage_below"] == 0.3 and declared["trigger.min_gap"] == 1
    assert "trigger.entropy_above" not in declared   # no producer in the node
    p, cfg = ros_node.node_config(declare({"config": "L+D", "detector": "d.yaml"}))
    with pytest.raises(InputError, match="config L\\+D is not one"):
        ros_node.node_semantics(p, cfg, declare({}))
    p, cfg = ros_node.node_config(declare({"config": "A5", "segmenter": "s.yaml"}))
    with pytest.raises(InputError, match="give detector too"):
        ros_node.node_semantics(p, cfg, declare({}))
