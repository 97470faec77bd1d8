"""QoS profiles shared by both backends, with the presets ROS 2 nodes use.

The names mirror ``rclpy.qos`` so node code reads the same on either backend;
the rclpy adapter converts them to ``rclpy.qos.QoSProfile``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace


class ReliabilityPolicy(enum.Enum):
    """Delivery guarantee (DDS RELIABILITY)."""

    RELIABLE = "reliable"
    BEST_EFFORT = "best_effort"


class HistoryPolicy(enum.Enum):
    """How many samples a writer/reader keeps (DDS HISTORY)."""

    KEEP_LAST = "keep_last"
    KEEP_ALL = "keep_all"


class DurabilityPolicy(enum.Enum):
    """Whether late joiners get already published samples (DDS DURABILITY)."""

    VOLATILE = "volatile"
    TRANSIENT_LOCAL = "transient_local"


@dataclass(frozen=True)
class QoSProfile:
    """The subset of ROS 2 QoS this project uses; defaults are ROS 2's default profile."""

    depth: int = 10
    reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE
    history: HistoryPolicy = HistoryPolicy.KEEP_LAST
    durability: DurabilityPolicy = DurabilityPolicy.VOLATILE

    def __post_init__(self) -> None:
        if self.history is HistoryPolicy.KEEP_LAST and self.depth < 1:
            raise ValueError(f"QoS keep_last needs depth >= 1, got {self.depth}")

    def with_(self, **changes: object) -> QoSProfile:
        """Return a copy with some policies changed (profiles are immutable)."""
        return replace(self, **changes)  # type: ignore[arg-type]


def as_profile(qos: QoSProfile | int) -> QoSProfile:
    """Accept an int depth like rclpy does (reliable, keep-last ``depth``, volatile)."""
    if isinstance(qos, QoSProfile):
        return qos
    if isinstance(qos, int) and not isinstance(qos, bool):
        return QoSProfile(depth=qos)
    raise TypeError(f"expected a QoSProfile or an int depth, got {qos!r}")


#: ROS 2 default for publishers/subscriptions: reliable, keep-last 10, volatile.
QOS_DEFAULT = QoSProfile()
#: What ros2_control uses for /joint_states and ~/commands (rmw "system default").
QOS_SYSTEM_DEFAULT = QoSProfile(depth=1)
#: How every ROS 2 node reads /clock.
QOS_CLOCK = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Sensor data: best effort, keep-last 5.
QOS_SENSOR_DATA = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Latched topics (fault inputs, descriptions): late joiners get the last sample.
QOS_LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
