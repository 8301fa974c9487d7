# The project's dependency graph. `make test` and `make replicate` are all a newcomer needs.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYTHONHASHSEED := 0
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: help venv test test-slow lint format lock bench clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

# The venv is rebuilt whenever environment.lock is newer than it.
$(STAMP): environment.lock
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r environment.lock
	$(PY) -c "import site, pathlib; pathlib.Path(site.getsitepackages()[0], 'replication-dev.pth').write_text('$(CURDIR)\n')"
	$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	touch $@

venv: $(STAMP)  ## create .venv from environment.lock

test: $(STAMP)  ## run the test suite (fast; the README's test command)
	$(PY) -m pytest -q -n 2 -m "not slow"

test-slow: $(STAMP)  ## run the long learning checks (marked slow)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)  ## ruff check + format check
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(STAMP)  ## ruff format + autofix
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

lock:  ## regenerate environment.lock from pyproject.toml
	$(PYTHON) tools/lock.py

bench: $(STAMP)  ## speed benchmarks (ratios measured side by side)
	$(PY) bench/env_speed.py

clean:  ## remove the venv and caches
	rm -rf $(VENV) .pytest_cache .ruff_cache
