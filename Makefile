# The two commands of the README: `make demo` (the main job) and `make test`.
# Both create .venv from the pinned requirements on first use.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench venv clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m kaplan_fcr_ros.sim.warm
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/kaplan-fcr prequal

# --durations: the slowest tests are listed at the end, so a slow new test shows at once.
# -n 2 --dist loadgroup (pytest-xdist): two worker processes, each test file a group of its
# own (test/conftest.py), so two files that run ROS graphs may run at once, each on its own
# block of domain ids.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=15 test

bench: $(STAMP)
	$(BIN)/python bench/bench_engine.py

clean:
	rm -rf runs build *.egg-info
