# dualarm on ROS 2 Jazzy: the colcon-built workspace, nodes on the system's rclpy with
# Jazzy's default RMW (Fast DDS, rmw_fastrtps_cpp; the venv's PyPI wheels use it too).
#   docker build -f docker/Dockerfile -t dualarm:jazzy .                (from the repository root)
#   docker run --rm -it --network host --ipc host dualarm:jazzy        (runs study.launch.py)
# See docker/README.md.
FROM ros:jazzy-ros-base

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1

# What the package.xml files name comes from apt via rosdep (below); these are the
# extras: pip, pytest and the mcap bag storage (`ros2 bag info` on the recorder's bags).
# The base image already has colcon and rosdep.
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-pytest ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /dualarm

# pip-only dependencies, pinned in requirements.txt (pin, example-robot-data, rosbags,
# matplotlib, PyYAML, pytest). Not from pip here: the "ros-" lines (PyPI's ROS 2 wheels;
# the image's rclpy and message packages serve, as `make` does with ROS_DISTRO=jazzy),
# colcon (the image's), ruff (a lint tool) and numpy, which stays Ubuntu's: the ROS
# message packages are compiled against it (constraint file). Debian's pip installs into
# /usr/local and leaves apt's packages in place, hence --break-system-packages.
COPY requirements.txt ./
RUN python3 -c 'import numpy; print("numpy==" + numpy.__version__)' > /tmp/constraints.txt \
    && grep -viE '^(ros-|colcon-|numpy==|ruff==)' requirements.txt > /tmp/requirements-pip.txt \
    && pip3 install --break-system-packages -r /tmp/requirements-pip.txt -c /tmp/constraints.txt

# The workspace: rosdep installs what the package.xml files name, colcon builds it into
# /dualarm/install (the entrypoint sources it; `ros2 run`/`ros2 launch` then find it).
COPY ros2_ws/ ros2_ws/
COPY urdf/ urdf/
COPY config/ config/
RUN apt-get update \
    && rosdep update --rosdistro jazzy \
    && rosdep install --from-paths ros2_ws/src --ignore-src --rosdistro jazzy -y \
    && rm -rf /var/lib/apt/lists/* \
    && . /opt/ros/jazzy/setup.sh \
    && colcon build --base-paths ros2_ws/src --event-handlers console_direct- \
    && . install/setup.sh \
    && python3 -c 'import dualarm_controller.controller_node, dualarm_msgs_util.bag, dualarm_study.cli'

# The tests and their configuration, and the benchmarks (bench/, run by hand).
COPY tests/ tests/
COPY bench/ bench/
COPY pyproject.toml ./
COPY docker/entrypoint.sh /entrypoint.sh

# Localhost discovery by default, like everything the project starts itself (widen with
# ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET). Containers talking to each other or to the host
# need --ipc host besides --network host: Fast DDS takes shared memory between
# participants on one host.
ENV RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "dualarm_sim", "study.launch.py"]
