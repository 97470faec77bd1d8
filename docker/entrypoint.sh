#!/bin/bash
# Source ROS 2 Jazzy and the dualarm workspace, then run the command (default: the study).
set -e
source /opt/ros/jazzy/setup.bash
source /dualarm/install/setup.bash
exec "$@"
