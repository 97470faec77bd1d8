"""A ROS 2 user's client of the running graph, with plain rclpy and no dualarm imports.

Run as a script (its own process) on ROS_DOMAIN_ID; prints one JSON object with what
it saw, for tests/graph/test_plain_rclpy_client.py to check. What it does is what
`ros2 node list`, `ros2 topic echo /joint_states`, `ros2 param list /scenario` and
`ros2 param set /scenario direction.arm1_joint1 -1.0` do.
"""

import json
import math
import sys
import time

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import ListParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

TIMEOUT_S = 30.0


def spin_until(executor, predicate, timeout_s=TIMEOUT_S):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def call(executor, client, request):
    if not client.wait_for_service(timeout_sec=TIMEOUT_S):
        raise SystemExit(f"service {client.srv_name} not available")
    future = client.call_async(request)
    spin_until(executor, future.done)
    return future.result()


def double_parameter(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=value))


def main():
    rclpy.init()
    node = Node("plain_client")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    out = {}

    wanted = {"/simulator", "/controller", "/scenario"}

    def names():
        return {ns.rstrip("/") + "/" + n for n, ns in node.get_node_names_and_namespaces()}

    spin_until(executor, lambda: wanted <= names())
    out["nodes"] = sorted(names())

    states = []
    node.create_subscription(JointState, "/joint_states", states.append, 10)
    spin_until(executor, lambda: len(states) >= 3)
    out["joint_state_names"] = list(states[-1].name) if states else []

    listed = call(executor, node.create_client(ListParameters, "/scenario/list_parameters"),
                  ListParameters.Request())
    out["scenario_parameters"] = sorted(listed.result.names)

    setter = node.create_client(SetParameters, "/scenario/set_parameters")
    request = SetParameters.Request(parameters=[double_parameter("direction.arm1_joint1", -1.0)])
    result = call(executor, setter, request).results[0]
    out["set_reversed"] = {"successful": result.successful, "reason": result.reason}

    gains = []

    def on_truth(msg):
        for name, value in zip(msg.name, msg.position, strict=True):
            if name == "direction_gain/arm1_joint1":
                gains.append(value)

    node.create_subscription(JointState, "/simulator/ground_truth", on_truth, 10)
    spin_until(executor, lambda: -1.0 in gains)
    out["truth_gain_seen"] = gains[-1] if gains else None

    request = SetParameters.Request(
        parameters=[double_parameter("direction.arm1_joint1", math.nan)])
    result = call(executor, setter, request).results[0]
    out["set_nan"] = {"successful": result.successful, "reason": result.reason}

    print(json.dumps(out))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
