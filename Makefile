# The two commands of the README:  `make train`  and  `make test`.
# Each creates .venv on first use (about 2 minutes on the reference machine) and reuses it after.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.gpslab-installed
export MUJOCO_GL ?= egl
export PYTHONHASHSEED ?= 0

.PHONY: setup train test test-fast bench lint clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,bench,cluster,ray,compare]"
	touch $(STAMP)

## Run the main job: gps-train on its default experiment (outputs under outputs/).
train: $(STAMP)
	$(VENV)/bin/gps-train $(ARGS)

## Run the test suite (fast tests and the marked end-to-end runs with small settings).
test: $(STAMP)
	$(PY) -m pytest -n 2 -q $(PYTEST_ARGS)

## Fast tests only.
test-fast: $(STAMP)
	$(PY) -m pytest -n 2 -q -m "not slow" $(PYTEST_ARGS)

## Benchmarks with small settings, each printed as a ratio measured side by side:
## iLQR vs crocoddyl, the backward pass's BLAS path, the S-step's early stop, Ray workers.
bench: $(STAMP)
	$(PY) -m gpslab.scripts.bench_ilqr --repeats 10
	$(PY) -m gpslab.scripts.bench_perf --small

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache
