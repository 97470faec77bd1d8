"""A fault sent as a ROS 2 user would send it: plain rclpy, no dualarm import.

The simulator takes rcl_interfaces/ParameterEvent on /scenario/faults, named as the
scenario node's parameters, reliable and transient-local (late joiners get it), e.g.

    ros2 topic pub --once --qos-durability transient_local /scenario/faults \
        rcl_interfaces/msg/ParameterEvent \
        "{changed_parameters: [{name: direction.arm1_joint1,
                                value: {type: 3, double_value: -0.5}}]}"
"""

from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

TOPIC = "/scenario/faults"
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


class PlainFaultPublisher(Node):
    """Publishes partial fault changes (``changed_parameters``) from sim time ``onset_s``."""

    def __init__(self) -> None:
        super().__init__("plain_fault_publisher")
        self.pub = self.create_publisher(ParameterEvent, TOPIC, QOS)

    def set_double(self, name: str, value: float, onset_s: float = 0.0) -> None:
        msg = ParameterEvent(node=self.get_fully_qualified_name(), changed_parameters=[
            Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                      double_value=value))])
        msg.stamp.sec = int(onset_s)
        msg.stamp.nanosec = int(round((onset_s - int(onset_s)) * 1e9))
        self.pub.publish(msg)
