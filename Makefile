# dualarm: `make demo` runs the main job, `make test` the tests.
# Both create .venv/ from the project's own files when it is missing or stale.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := ros2_ws/src/dualarm_msgs_util ros2_ws/src/dualarm_sim ros2_ws/src/dualarm_controller
SETUPS := $(foreach p,$(PACKAGES),$(p)/setup.py)

.PHONY: demo test lint bench venv clean

venv: $(STAMP)

$(STAMP): requirements.txt $(SETUPS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip setuptools wheel
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps $(foreach p,$(PACKAGES),-e $(p))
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

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
