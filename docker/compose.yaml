# The dualarm graph as four containers on ROS 2 Jazzy (rclpy, Fast DDS: rmw_fastrtps_cpp).
#   docker compose -f docker/compose.yaml up --build        # Ctrl-C or `down` ends the run
#   LAW=ssmc MODE=realtime docker compose -f docker/compose.yaml up
#   docker compose -f docker/compose.yaml run --rm tests    # the tests with rclpy
# Host networking + localhost discovery: the containers (and ROS 2 tools on the host
# with the same ROS_DOMAIN_ID) see each other, nothing leaves the machine. `ipc: host`
# because Fast DDS moves data between participants on one host over shared memory.
name: dualarm

x-node: &node
  image: dualarm:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  network_mode: host
  ipc: host
  environment:
    RMW_IMPLEMENTATION: rmw_fastrtps_cpp
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
    ROS_AUTOMATIC_DISCOVERY_RANGE: ${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
  init: true
  stop_grace_period: 20s

# Each node gets its configuration as ROS parameter files (relative to /dualarm): the
# description to all, the scenario to all three, the controller file (gains, and the one
# rate_hz under /**) to the controller and the simulator. `-p controller:law:=...` names
# the node: a plain `-p law:=...` is a rule for every node (`/**`), and the controller
# file's own `controller:` law outranks it.
services:
  simulator:
    <<: *node
    command: ["ros2", "run", "dualarm_sim", "simulator", "--ros-args",
              "--params-file", "config/dualarm.yaml",
              "--params-file", "config/controller.yaml",
              "--params-file", "${SCENARIO:-config/study_paper.yaml}",
              "-p", "mode:=${MODE:-lockstep}"]

  controller:
    <<: *node
    depends_on: [simulator]
    command: ["ros2", "run", "dualarm_controller", "controller", "--ros-args",
              "--params-file", "config/dualarm.yaml",
              "--params-file", "config/controller.yaml",
              "--params-file", "${SCENARIO:-config/study_paper.yaml}",
              "-p", "controller:law:=${LAW:-proposed}", "-p", "use_sim_time:=true"]

  scenario:
    <<: *node
    depends_on: [simulator]
    command: ["ros2", "run", "dualarm_sim", "scenario", "--ros-args",
              "--params-file", "config/dualarm.yaml",
              "--params-file", "${SCENARIO:-config/study_paper.yaml}",
              "-p", "use_sim_time:=true"]

  recorder:
    <<: *node
    # Started first so the bag holds the whole run; SIGTERM finalises the bag.
    command: ["ros2", "run", "dualarm_msgs_util", "recorder",
              "--out", "/bags/${BAG:-study}", "--storage", "${STORAGE:-mcap}"]
    volumes:
      - bags:/bags

  tests:
    <<: *node
    profiles: [test]
    working_dir: /dualarm
    command: ["python3", "-m", "pytest", "-q", "tests"]

volumes:
  # `docker compose -f docker/compose.yaml cp recorder:/bags ./runs/` copies the bags out,
  # or replace with a bind mount such as `../runs/bags:/bags`.
  bags:
