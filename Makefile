# The project's dependency graph. `make test` and `make replicate` are all a newcomer needs.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# The venv's stamp is named by environment.lock's content (the first 16 hex digits of its
# SHA-256): a checkout or `touch` that only changes its mtime rebuilds nothing, a changed lock
# rebuilds the venv.
LOCK_HASH := $(shell sha256sum environment.lock 2>/dev/null | cut -c1-16)
ifeq ($(LOCK_HASH),)
$(error cannot hash environment.lock (sha256sum missing, or no environment.lock here))
endif
STAMP := $(VENV)/.installed-$(LOCK_HASH)
export MUJOCO_GL ?= egl
export PYTHONHASHSEED := 0
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: help venv test test-slow test-lab lint format lock bench clean replicate lab view check-viewer cross-check-ode

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

# The venv is rebuilt whenever environment.lock's content changes (STAMP). Its IPython
# kernels load replication.parameters as an extension: papermill's injected parameters run
# only if they are plain `name = literal` lines (README, "Direct papermill").
KERNEL_CONFIG := $(VENV)/etc/ipython/ipython_kernel_config.py
define KERNEL_CONFIG_TEXT
# Written by the Makefile: papermill's injected parameters are checked before they run.
c.InteractiveShellApp.extensions.append("replication.parameters")
endef
export KERNEL_CONFIG_TEXT

$(STAMP):
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r environment.lock
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	touch $@

$(KERNEL_CONFIG): $(STAMP)
	mkdir -p $(@D) && printf '%s\n' "$$KERNEL_CONFIG_TEXT" > $@

venv: $(STAMP) $(KERNEL_CONFIG)  ## create .venv from environment.lock

test: $(STAMP) $(KERNEL_CONFIG)  ## run the test suite (fast; the README's test command)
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
# make replicate ONLY=02_qlearning EPISODES=300 ITERATIONS=1000   one notebook, own settings
# make replicate WAIT=1          wait for a pipeline of other settings on the results dir
# With DASK_SCHEDULER=tcp://host:port (or tls://) set, the sweeps run on that Dask cluster.
# The recipe execs the pipeline: it is make's own child, and ends with make (killed, or
# signalled alone: replication/lifetime.py).
SEEDS ?=
SCENARIO ?=
QUICK ?=
EPISODES ?=
ITERATIONS ?=
ONLY ?=
WAIT ?=
RRD ?=
PIPELINE_ARGS = $(if $(QUICK),--quick) $(if $(SEEDS),--seeds $(SEEDS)) $(if $(SCENARIO),--scenario $(SCENARIO)) $(if $(EPISODES),--episodes $(EPISODES)) $(if $(ITERATIONS),--iterations $(ITERATIONS)) $(if $(ONLY),--only $(ONLY)) $(if $(WAIT),--wait)

replicate: $(STAMP) $(KERNEL_CONFIG)  ## every notebook into results/ (QUICK=1, SEEDS="0 1", SCENARIO=name, ONLY=, EPISODES=, ITERATIONS=, WAIT=1)
	@$(VENV)/bin/jupyter kernelspec list 2>/dev/null | grep -q '^ *replication ' || \
		$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	exec $(PY) -m replication.pipeline $(PIPELINE_ARGS)

# The same pipeline on a real Dask cluster of separate processes on this machine: a
# scheduler on 127.0.0.1 and CLUSTER_WORKERS single-threaded workers of this venv, started
# for the pipeline and stopped when it ends, however it ends (replication/runs/cluster.py).
CLUSTER_WORKERS ?= 2
.PHONY: cluster-replicate
cluster-replicate: $(STAMP) $(KERNEL_CONFIG)  ## `make replicate` (same options) on a local Dask cluster: `dask scheduler` + CLUSTER_WORKERS=2 `dask worker --nthreads 1`, stopped at the end
	@$(VENV)/bin/jupyter kernelspec list 2>/dev/null | grep -q '^ *replication ' || \
		$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	exec $(PY) -m replication.runs.cluster --workers $(CLUSTER_WORKERS) -- $(PY) -m replication.pipeline $(PIPELINE_ARGS)

# make lab PORT=8899 RESULTS=1: PORT defaults to 8888 here (the viewer's default is 9090).
RESULTS ?=
LAB_PORT = $(if $(filter file undefined,$(origin PORT)),8888,$(PORT))
lab: $(STAMP)  ## JupyterLab on notebooks/ (PORT=, default 8888; RESULTS=1: with the executed notebooks too; kernel 'replication'; as root it adds --allow-root)
	@$(VENV)/bin/jupyter kernelspec list 2>/dev/null | grep -q '^ *replication ' || \
		$(PY) -m ipykernel install --sys-prefix --name replication --display-name "replication (.venv)" >/dev/null
	$(PY) -m replication.outputs.lab $(if $(RESULTS),--results,--notebook-dir=notebooks) --port=$(LAB_PORT)

WEB ?=
PORT ?= 9090
view: $(STAMP)  ## the Rerun viewer on a recording and its blueprint (RRD=path, default the first under $$REPLICATION_RESULTS or results/; WEB=1, or no $$DISPLAY: web viewer on 127.0.0.1:PORT)
	$(PY) -m replication.outputs.viewer $(if $(WEB),--web) --port $(PORT) $(if $(RRD),"$(RRD)")

# Optional (not part of test): every tab of each recording clicked in Rerun's web viewer in
# headless Chromium with software GL (Debian's chromium, installed if missing); fails
# unless every time-series view drew lines. A screenshot per tab in CHECK_VIEWER_DIR.
CHECK_VIEWER_DIR ?= build/check-viewer
check-viewer: $(STAMP)  ## optional: every tab of RRD (default: every recording) clicked in headless Chromium; fails unless each plot drew lines (screenshots in build/check-viewer/)
	@command -v chromium >/dev/null 2>&1 || { \
		echo "installing Debian's chromium"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && \
		DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium; }
	$(PY) tools/check_viewer.py $(if $(RRD),"$(RRD)") --out-dir "$(CHECK_VIEWER_DIR)"

# The authors' DQN beside SB3 DQN and PPO, over seeds (its output is not committed).
PEERS_SCENARIO ?= learnable
PEERS_SEEDS ?= 0 1 2 3 4
.PHONY: peers
peers: $(STAMP)  ## the authors' DQN vs SB3 DQN and PPO over seeds -> docs/peers/<scenario>.{json,csv,md} (PEERS_SCENARIO=, PEERS_SEEDS=)
	$(PY) examples/peers.py --scenario $(PEERS_SCENARIO) --seeds $(PEERS_SEEDS) --jobs 2 --out docs/peers
