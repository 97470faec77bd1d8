"""`scenario` node: publishes the fault timeline and announces phases as sim time passes.

The whole schedule goes out at start-up on /scenario/faults (latched), each
message with its onset time, so the simulator applies every fault at exactly its
step even in lockstep; the node then logs each phase as /clock reaches it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util import topics

from .faults import schedule_messages
from .model import build_model, load_description
from .scenario import load_timeline


class ScenarioNode:
    def __init__(self, parameter_overrides: dict | None = None,
                 args: Sequence[str] | None = None) -> None:
        node = rt.create_node("scenario", parameter_overrides=parameter_overrides, args=args)
        self.node = node
        scenario_file = node.declare_parameter("scenario_file", "config/study_paper.yaml").value
        description_file = node.declare_parameter("description_file",
                                                  "config/dualarm.yaml").value
        description = load_description(description_file)
        arms = build_model(description)
        self.timeline = load_timeline(scenario_file, arms.joint_names, description.arm_names)
        string = rt.message_type(topics.FAULTS.ros_type)
        self.pub = node.create_publisher(string, topics.FAULTS.name, topics.FAULTS.qos)
        self.messages = schedule_messages(self.timeline, arms.joint_names,
                                          description.arm_names)
        for text in self.messages:
            self.pub.publish(string(data=text))
        self._onsets = [(json.loads(m)["onset_s"], json.loads(m)["phase"]) for m in self.messages]
        self._announced = 0
        node.create_timer(0.01, self._announce)
        node.get_logger().info(f"published {len(self.messages)} fault phases from "
                               f"{self.timeline.source}")

    def _announce(self) -> None:
        t = self.node.get_clock().now().nanoseconds / 1e9
        while self._announced < len(self._onsets) and self._onsets[self._announced][0] <= t:
            onset, phase = self._onsets[self._announced]
            self.node.get_logger().info(f"phase '{phase}' from t = {onset:g} s")
            self._announced += 1


def build(parameter_overrides: dict | None = None,
          args: Sequence[str] | None = None) -> ScenarioNode:
    return ScenarioNode(parameter_overrides, args)


def main(args: Sequence[str] | None = None) -> None:
    from dualarm_msgs_util.node_main import run_node

    run_node(lambda: build(), args)


if __name__ == "__main__":
    main()
