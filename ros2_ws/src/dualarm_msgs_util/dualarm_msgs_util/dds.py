"""The DDS settings every dualarm process takes before its first rclpy.init.

- Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the
  caller chose otherwise: widening it is an explicit opt-in.
- Fast DDS participants announce a 2 s lease instead of Fast DDS's 20 s
  (fastdds_participant.xml), so the endpoints of a node killed outright leave the graph
  within 2 s: a controller restarted after kill -9 is no longer taken for a second graph
  for 20 s. A profile file the user names (FASTRTPS_DEFAULT_PROFILES_FILE or
  FASTDDS_DEFAULT_PROFILES_FILE) is left as it is.

Both are environment variables, so the node processes a supervisor starts inherit them.
"""

from __future__ import annotations

import os
from pathlib import Path

DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: Fast DDS 2.x (Jazzy's) reads this one; 3.x reads FASTDDS_DEFAULT_PROFILES_FILE.
PROFILES_ENVS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
PARTICIPANT_PROFILE = Path(__file__).with_name("fastdds_participant.xml")


def localhost_discovery() -> None:
    """Keep DDS discovery on this machine unless the caller chose otherwise (set before
    ``rclpy.init`` by everything this project starts itself; children inherit it)."""
    os.environ.setdefault(DISCOVERY_RANGE_ENV, "LOCALHOST")
    participant_defaults()


def participant_defaults() -> None:
    """Our Fast DDS participant profile (the short lease), unless the user named one."""
    if not any(os.environ.get(name) for name in PROFILES_ENVS):
        for name in PROFILES_ENVS:
            os.environ[name] = str(PARTICIPANT_PROFILE)
