"""/controller/info has one definition (dualarm_controller.info): the controller node
latches it, and a bag of a headless run carries the same object, which the report from
bags reads."""

from __future__ import annotations

import json

from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from dualarm_controller.controller_node import ControllerNode
from dualarm_controller.info import controller_info
from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.node_main import spin_until
from dualarm_study.analysis.from_bag import load_run, report_from_bags
from dualarm_study.node_processes import params_file_args
from dualarm_study.spec import load_spec

from ..conftest import STUDY_FILES

LAW = "ssmc"
#: How long the latched message may take to arrive in this process (s).
LATCH_TIMEOUT_S = 10.0
#: Control steps of the headless run the bag holds: enough for a complete sample.
BAG_STEPS = 20


def test_the_node_latches_what_controller_info_builds(executor) -> None:
    spec = load_spec()
    controller = ControllerNode(cli_args=params_file_args(*STUDY_FILES), parameter_overrides=[
        Parameter("law", value=LAW), Parameter("publish_ros2_control", value=False)])
    listener = Node("info_listener")
    received: list[str] = []
    listener.create_subscription(String, tp.CONTROLLER_INFO.name,
                                 lambda msg: received.append(msg.data), tp.CONTROLLER_INFO.qos)
    try:
        executor.add_node(controller)
        executor.add_node(listener)
        assert spin_until(executor, lambda: bool(received), LATCH_TIMEOUT_S)
    finally:
        controller.destroy_node()
        listener.destroy_node()
    assert received[0] == json.dumps(controller_info(spec.law_config(LAW), spec.model))


def test_a_bag_of_a_headless_run_carries_the_node_s_info(study_source_bag, tmp_path) -> None:
    spec = load_spec()
    expected = controller_info(spec.law_config(LAW), spec.model)
    assert set(expected) == {"law", "gain_set", "rate_hz", "joints", "n_arms", "arms",
                             "signals"}
    bag = study_source_bag(LAW, tmp_path / "bag", BAG_STEPS)
    assert load_run(bag).info == expected
    meta = report_from_bags([bag], tmp_path / "report", figures=False)["meta"]
    assert meta["gain_set"] == spec.controller.gain_set
    assert meta["rate_hz"] == spec.rate_hz
