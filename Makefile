# One-command set-up: `make demo` runs the main job, `make test` the tests.
SHELL := /bin/bash
PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PACKAGES := src/auv_ros src/auv_dynamics src/auv_controllers src/auv_cage_target src/auv_sim src/auv_bringup

# What the PyPI ROS wheels need: the ament index lives in the venv prefix.
export AMENT_PREFIX_PATH := $(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export MPLBACKEND := Agg

NODE_STAMP := tests/node_modules/.installed
KERNEL_STAMP := $(VENV)/.kernel_compiled

.PHONY: setup test demo bench clean
setup: $(STAMP) $(NODE_STAMP) $(KERNEL_STAMP)

$(STAMP): requirements.txt $(foreach p,$(PACKAGES),$(p)/setup.py)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation $(foreach p,$(PACKAGES),-e $(p))
	$(PY) -m auv_bringup.ament_register $(VENV) $(PACKAGES) >/dev/null
	@touch $(STAMP)

# numba's cache of the Monte-Carlo kernel (in the venv), compiled once rather than by the first
# study of every process
$(KERNEL_STAMP): $(STAMP) src/auv_sim/auv_sim/kernel.py src/auv_sim/auv_sim/kernel_loops.py
	$(PY) -m auv_bringup.warm_kernel
	@touch $(KERNEL_STAMP)

# Foxglove's reference client for tests/test_foxglove.py: the lock file's exact versions, from
# npm's cache when it has them (no registry needed then); skipped where the machine has no npm.
$(NODE_STAMP): tests/package.json tests/package-lock.json
	@if command -v npm >/dev/null; then \
	  cd tests && npm ci --prefer-offline --no-audit --no-fund --loglevel=error && touch node_modules/.installed; \
	else echo "make setup: no npm on this machine: tests/test_foxglove.py will skip its client tests"; fi

test: setup
	$(PY) -m pytest -q tests

demo: setup
	$(VENV)/bin/auv demo --out demo_out

bench: setup
	@# the slow tests (the 240 s sweeps), then the benchmarks even if one failed
	$(PY) -m pytest -q -m slow tests; status=$$?; \
	  $(PY) benchmarks/run.py --out benchmarks/results.json && exit $$status

clean:
	rm -rf $(VENV) demo_out tests/node_modules
