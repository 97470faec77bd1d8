# dualarm on ROS 2 Jazzy: colcon-built workspace, rclpy backend, rmw_cyclonedds_cpp.
#   docker build -f docker/Dockerfile -t dualarm:jazzy .      (from the repository root)
#   docker run --rm -it --network host dualarm:jazzy          (runs study.launch.py)
# See docker/README.md.
FROM ros:jazzy-ros-base

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1

# Python dependencies rosdep knows come from apt (via the package.xml files, below);
# these are the extra tools: pip, the Cyclone RMW and the mcap bag storage.
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-pytest \
        ros-jazzy-rmw-cyclonedds-cpp ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /dualarm

# pip-only dependencies, pinned in requirements.txt (pin, example-robot-data, rosbags,
# cyclonedds, matplotlib, PyYAML, pytest). numpy stays Ubuntu's: the ROS message
# packages are compiled against it, so pip must not replace it (constraint file);
# ruff is a lint tool only. Debian's pip installs into /usr/local and leaves apt's
# packages in place, hence --break-system-packages.
COPY requirements.txt ./
RUN python3 -c 'import numpy; print("numpy==" + numpy.__version__)' > /tmp/constraints.txt \
    && grep -viE '^(numpy|ruff)==' requirements.txt > /tmp/requirements-pip.txt \
    && pip3 install --break-system-packages -r /tmp/requirements-pip.txt -c /tmp/constraints.txt

# The workspace: rosdep installs what the package.xml files name, colcon builds it.
COPY ros2_ws/ ros2_ws/
COPY urdf/ urdf/
COPY config/ config/
RUN apt-get update \
    && rosdep update --rosdistro jazzy \
    && rosdep install --from-paths ros2_ws/src --ignore-src --rosdistro jazzy -y \
    && rm -rf /var/lib/apt/lists/* \
    && . /opt/ros/jazzy/setup.sh \
    && colcon build --base-paths ros2_ws/src --event-handlers console_direct-

COPY tests/ tests/
COPY pyproject.toml ./
COPY docker/entrypoint.sh /entrypoint.sh

# Our graph talks to ROS 2 nodes over rmw_cyclonedds_cpp; localhost only by default,
# like the Cyclone backend (widen with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET).
ENV RMW_IMPLEMENTATION=rmw_cyclonedds_cpp \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    DUALARM_BACKEND=rclpy

ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "dualarm_sim", "study.launch.py"]
