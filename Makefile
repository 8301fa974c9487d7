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

.PHONY: help venv test test-slow test-lab lint format lock bench clean replicate lab view check-viewer cross-check-ode

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

# The venv is rebuilt whenever environment.lock is newer than it.
$(STAMP): environment.lock
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r environment.lock
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	touch $@

venv: $(STAMP)  ## create .venv from environment.lock

test: $(STAMP)  ## run the test suite (fast; the README's test command)
	$(PY) -m pytest -q -n 2 --dist loadgroup -m "not slow and not lab"

test-lab: $(STAMP)  ## a fresh JupyterLab server opens every notebook: no server error, no kernel warning (about a minute)
	$(PY) -m pytest -q -p no:xdist -m lab tests/test_lab.py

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

bench: $(STAMP)  ## speed benchmarks (ratios measured side by side; about half an hour; run it alone)
	$(PY) bench/compile_time.py
	$(PY) bench/env_speed.py
	$(PY) bench/train_speed.py --scenario learnable
	$(PY) bench/train_speed.py --scenario gazebo

# Optional engine cross-check (not part of test or replicate): the URDF robot in ODE, the
# engine Gazebo classic ran (Debian's python3-pyode under the system python), against the
# project's MuJoCo model, in the authors' velocity-reset world. Writes CROSS_CHECK_DIR.
SYSTEM_PYTHON := /usr/bin/python3
CROSS_CHECK_DIR ?= build/cross-check-ode
cross-check-ode: $(STAMP)  ## optional: ODE (Debian python3-pyode) vs MuJoCo in the velocity-reset world, one table
	@$(SYSTEM_PYTHON) -c "import ode, numpy" 2>/dev/null || { \
		echo "installing Debian's python3-pyode and python3-numpy"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq python3-pyode python3-numpy; }
	$(SYSTEM_PYTHON) tools/ode_crosscheck.py --out $(CROSS_CHECK_DIR)/ode.json
	$(PY) -m replication.crosscheck --ode $(CROSS_CHECK_DIR)/ode.json --out-dir $(CROSS_CHECK_DIR)

clean:  ## remove the venv and caches
	rm -rf $(VENV) .pytest_cache .ruff_cache

# --- replication: notebooks -> results/ ------------------------------------------------
# make replicate                 the paper's settings: 1500 episodes x 2000 iterations, 5 seeds
# make replicate QUICK=1         the same pipeline, small (a few minutes)
# make replicate SEEDS="0 1 2" SCENARIO=paper
# With DASK_SCHEDULER=tcp://host:port set, the sweeps run on that Dask cluster.
SEEDS ?=
SCENARIO ?=
QUICK ?=
RRD ?= $(firstword $(sort $(wildcard results/recordings/*.rrd)))

replicate: $(STAMP)  ## every notebook into results/ (QUICK=1, SEEDS="0 1", SCENARIO=name)
	@$(VENV)/bin/jupyter kernelspec list 2>/dev/null | grep -q '^ *replication ' || \
		$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	$(PY) -m replication.pipeline $(if $(QUICK),--quick) $(if $(SEEDS),--seeds $(SEEDS)) $(if $(SCENARIO),--scenario $(SCENARIO))

lab: $(STAMP)  ## JupyterLab on notebooks/ (the .py notebooks open as notebooks, kernel 'replication'; replication/lab.py)
	@$(VENV)/bin/jupyter kernelspec list 2>/dev/null | grep -q '^ *replication ' || \
		$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	$(PY) -m replication.lab --notebook-dir=notebooks $(if $(filter 0,$(shell id -u)),--allow-root)

WEB ?=
PORT ?= 9090
view: $(STAMP)  ## the Rerun viewer on a recording and its blueprint (RRD=path; WEB=1, or no $$DISPLAY: web viewer on 127.0.0.1:PORT)
	@test -n "$(RRD)" || { echo "no recording: run 'make replicate' first or pass RRD=path.rrd"; exit 1; }
	$(PY) -m replication.viewer $(if $(WEB),--web) --port $(PORT) $(RRD)

# Optional (not part of test): the web viewer in headless Chromium with software GL
# (Debian's chromium, installed if missing), a screenshot, and a check it is not blank.
CHECK_VIEWER_PNG ?= build/check-viewer.png
check-viewer: $(STAMP)  ## optional: screenshot the web viewer on RRD in headless Chromium (build/check-viewer.png); fails if blank
	@test -n "$(RRD)" || { echo "no recording: run 'make replicate' first or pass RRD=path.rrd"; exit 1; }
	@command -v chromium >/dev/null 2>&1 || { \
		echo "installing Debian's chromium"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium; }
	$(PY) tools/check_viewer.py $(RRD) --out $(CHECK_VIEWER_PNG)

# The authors' DQN beside SB3 DQN and PPO, over seeds (docs/peers.md states what it measured).
PEERS_SCENARIO ?= learnable
PEERS_SEEDS ?= 0 1 2 3 4
.PHONY: peers
peers: $(STAMP)  ## the authors' DQN vs SB3 DQN and PPO over seeds -> docs/peers/<scenario>.{json,csv,md} (PEERS_SCENARIO=, PEERS_SEEDS=)
	$(PY) examples/peers.py --scenario $(PEERS_SCENARIO) --seeds $(PEERS_SEEDS) --jobs 2 --out docs/peers
