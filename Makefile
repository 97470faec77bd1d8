# dualarm: `make demo` runs the main job, `make test` the tests, `make build` the
# colcon build of ros2_ws/ (build/, install/; then `. install/setup.sh; ros2 run ...`).
# All create .venv/ from the project's own files when it is missing or stale.
#
# Without ROS: rclpy and the message packages are PyPI's ROS 2 Jazzy wheels pinned in
# requirements.txt. In a sourced ROS 2 Jazzy (ROS_DISTRO=jazzy) the venv is made with
# --system-site-packages and pip skips the requirements starting with "ros-": the
# system's rclpy serves. numpy then stays the system's too (a pip constraint), as in
# docker/Dockerfile: Jazzy's message packages are compiled against it. Switching between
# the two re-creates .venv.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PACKAGES := ros2_ws/src/dualarm_msgs_util ros2_ws/src/dualarm_description ros2_ws/src/dualarm_sim \
	ros2_ws/src/dualarm_controller ros2_ws/src/dualarm_study
SETUPS := $(foreach p,$(PACKAGES),$(p)/setup.py)

ifeq ($(ROS_DISTRO),jazzy)
STAMP := $(VENV)/.installed-jazzy
SYSTEM_SITE := true
VENV_ARGS := --system-site-packages
else
STAMP := $(VENV)/.installed
SYSTEM_SITE := false
VENV_ARGS :=
endif

# colcon with the venv's Python, so the scripts it installs run with the venv's Python
# (their shebang); over a system colcon (ROS_DISTRO=jazzy) there may be no .venv/bin/colcon.
COLCON = $(if $(wildcard $(BIN)/colcon),$(BIN)/colcon,$(BIN)/python -c \
	'import sys; from colcon_core.command import main; sys.exit(main())')
COLCON_ARGS ?=

.PHONY: demo test lint bench build venv clean

venv: $(STAMP)

$(STAMP): requirements.txt $(SETUPS)
	@if [ -f $(VENV)/pyvenv.cfg ] && \
	    ! grep -qx 'include-system-site-packages = $(SYSTEM_SITE)' $(VENV)/pyvenv.cfg; then \
	    echo "$(VENV) has include-system-site-packages != $(SYSTEM_SITE): re-creating it"; \
	    rm -rf $(VENV); fi
	$(PYTHON) -m venv $(VENV_ARGS) $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip setuptools wheel
ifeq ($(ROS_DISTRO),jazzy)
	@$(BIN)/python -c 'import rclpy, sensor_msgs.msg, numpy' || { echo "ROS_DISTRO=jazzy" \
	    "but the system's rclpy is missing: source /opt/ros/jazzy/setup.sh"; exit 1; }
	grep -vE '^(ros-|numpy==)' requirements.txt > $(VENV)/requirements-jazzy.txt
	$(BIN)/python -c 'import numpy; print("numpy==" + numpy.__version__)' \
	    > $(VENV)/constraints-jazzy.txt
	$(BIN)/python -m pip install --quiet -r $(VENV)/requirements-jazzy.txt \
	    -c $(VENV)/constraints-jazzy.txt
else
	$(BIN)/python -m pip install --quiet -r requirements.txt
endif
# One package per pip call, in PACKAGES order: in one call pip may install
# dualarm_study's `dualarm` script and then remove it with an older
# dualarm_controller that still listed it (a venv made before the script moved).
	for p in $(PACKAGES); do $(BIN)/python -m pip install --quiet --no-deps -e $$p || exit 1; done
	rm -f $(VENV)/.installed $(VENV)/.installed-jazzy
	touch $(STAMP)

# The paper's 40 s study over the node graph (one process per node, lockstep), one bag
# per controller, then the comparison report: everything under runs/<timestamp>/.
demo: $(STAMP)
	$(BIN)/dualarm study --controllers proposed,ssmc --out runs/$$(date +%Y%m%d-%H%M%S)

test: $(STAMP)
	$(BIN)/python -m pytest -q tests

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python bench/bench_headless_study.py
	$(BIN)/python bench/bench_graph.py lockstep
	$(BIN)/python bench/bench_graph.py realtime
	$(BIN)/python bench/bench_recorder.py
	$(BIN)/python bench/bench_direction_sweep.py
	$(BIN)/python bench/bench_direction_oracle.py

# The workspace as a ROS 2 install: build/, install/ and log/ here (gitignored).
# `make build COLCON_ARGS=--symlink-install` for a development install.
build: $(STAMP)
	$(COLCON) build --base-paths ros2_ws/src --build-base build --install-base install \
	    $(COLCON_ARGS)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build install log
